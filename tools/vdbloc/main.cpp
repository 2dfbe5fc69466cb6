// vdbloc: one program, one subcommand per task (see `vdbloc --help`).
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <unistd.h>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/atomic_file.hpp"

namespace vdbloc::cli {

std::vector<CommandEntry>& registry() {
  static std::vector<CommandEntry> r;
  return r;
}

void writeTextAtomic(const std::string& path, const std::string& text) { writeFileAtomic(path, text); }

}  // namespace vdbloc::cli

int main(int argc, char** argv) {
  CLI::App app{"vdbloc: GPU-accelerated LiDAR map-based localization"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "vdbloc 0.1.0");
  // Logs go to stderr: stdout is reserved for results (--json objects, tables).
  spdlog::set_default_logger(spdlog::stderr_color_mt("vdbloc"));
  spdlog::set_level(spdlog::level::warn);
  app.add_flag_function("-v,--verbose", [](std::int64_t) { spdlog::set_level(spdlog::level::debug); },
                        "Log details to stderr");
  auto& reg = vdbloc::cli::registry();
  std::sort(reg.begin(), reg.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  for (auto& c : reg) c.setup(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // Bad arguments: one line on stderr, exit 1 (the command-line contract).
    std::fprintf(stderr, "vdbloc: error: %s (see --help)\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vdbloc: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
