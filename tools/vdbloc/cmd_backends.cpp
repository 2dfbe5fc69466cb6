// vdbloc backends [--json]: what each compute backend can do on this machine.
#include <nlohmann/json.hpp>

#include <iostream>

#include "command.hpp"
#include "vdbloc/core/backend.hpp"

namespace {
void setup(CLI::App& app) {
  auto* cmd = app.add_subcommand("backends", "Show which compute backends are built and which devices answer");
  auto json = std::make_shared<bool>(false);
  cmd->add_flag("--json", *json, "Print one JSON object");
  cmd->callback([json] {
    using namespace vdbloc;
    if (!*json) {
      std::cout << describeBackends();
      return;
    }
    auto st = [](const BackendStatus& s) {
      return nlohmann::json{{"compiled", s.compiled}, {"available", s.available}, {"device", s.device},
                            {"cpu_device", s.cpu_device}, {"reason", s.reason}};
    };
    nlohmann::json j{{"cpu", {{"compiled", true}, {"available", true}}},
                     {"cuda", st(cudaStatus())},
                     {"vulkan", st(vulkanStatus(true))},
                     {"auto", toString(resolveBackend(Backend::Auto))}};
    std::cout << j.dump() << "\n";
  });
}
VDBLOC_REGISTER_COMMAND("backends", setup);
}  // namespace
