// Subcommand registry of the vdbloc program. Each cmd_*.cpp registers itself with a static
// VDBLOC_REGISTER_COMMAND(name, setup) so that adding a subcommand touches no other file.
#pragma once

#include <CLI/CLI.hpp>

#include <functional>
#include <string>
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

}  // namespace vdbloc::cli

#define VDBLOC_CONCAT_(a, b) a##b
#define VDBLOC_CONCAT(a, b) VDBLOC_CONCAT_(a, b)
#define VDBLOC_REGISTER_COMMAND(name, fn) \
  static ::vdbloc::cli::Registrar VDBLOC_CONCAT(vdbloc_cmd_, __LINE__)(name, fn)
