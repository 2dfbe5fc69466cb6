// Subcommand registry of the vdbloc program. Each cmd_*.cpp registers itself with a static
// VDBLOC_REGISTER_COMMAND(name, setup) so that adding a subcommand touches no other file.
#pragma once

#include <CLI/CLI.hpp>

#include <filesystem>
#include <functional>
#include <string>
#include <system_error>
#include <vector>

namespace vdbloc::cli {

/// Called once at start-up: adds the subcommand to `app` and sets its callback. The callback
/// throws vdbloc::Error (or std::exception) on bad input; main() prints one line and exits 1.
using CommandSetup = std::function<void(CLI::App& app)>;

struct CommandEntry {
  std::string name;
  CommandSetup setup;
};

std::vector<CommandEntry>& registry();

struct Registrar {
  Registrar(const std::string& name, CommandSetup s) { registry().push_back({name, std::move(s)}); }
};

/// Writes a text file atomically (temporary file in the same folder, then rename).
void writeTextAtomic(const std::string& path, const std::string& text);

/// Runs f() and returns its result. If it throws and the output folder `out` did not exist before,
/// `out` is removed again when it is still empty (a failed run leaves no folder of its own behind);
/// then the exception goes on.
template <typename F>
auto removeNewEmptyFolderOnFailure(const std::string& out, F&& f) -> decltype(f()) {
  std::error_code ec;
  const bool existed = out.empty() || std::filesystem::exists(out, ec);
  try {
    return f();
  } catch (...) {
    if (!existed) std::filesystem::remove(out, ec);  // fails (and is ignored) unless the folder is empty
    throw;
  }
}

}  // namespace vdbloc::cli

#define VDBLOC_CONCAT_(a, b) a##b
#define VDBLOC_CONCAT(a, b) VDBLOC_CONCAT_(a, b)
#define VDBLOC_REGISTER_COMMAND(name, fn) \
  static ::vdbloc::cli::Registrar VDBLOC_CONCAT(vdbloc_cmd_, __LINE__)(name, fn)
