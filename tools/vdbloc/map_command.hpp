// The `vdbloc map` command group. Any cmd_*.cpp can add a subcommand to it:
//   VDBLOC_REGISTER_COMMAND("map accumulate", [](CLI::App& app) {
//     auto* sub = vdbloc::cli::mapCommand(app)->add_subcommand("accumulate", "...");  ... });
#pragma once

#include <CLI/CLI.hpp>

namespace vdbloc::cli {

/// Returns the `map` subcommand of app, creating it on first use.
inline CLI::App* mapCommand(CLI::App& app) {
  for (CLI::App* s : app.get_subcommands([](CLI::App* a) { return a->get_name() == "map"; })) return s;
  CLI::App* m = app.add_subcommand("map", "Prior maps: build level-set maps and inspect them");
  m->require_subcommand(1);
  return m;
}

}  // namespace vdbloc::cli
