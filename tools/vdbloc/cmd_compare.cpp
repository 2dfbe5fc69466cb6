// vdbloc compare: the localization experiment matrix (methods x submaps x backends) with a
// Markdown table and PNG plots.
#include <iostream>

#include "command.hpp"
#include "compare_run.hpp"
#include "input_args.hpp"
#include "vdbloc/core/backend.hpp"

namespace {

void setup(CLI::App& app) {
  auto a = std::make_shared<vdbloc::cli::InputArgs>();
  auto out = std::make_shared<std::string>();
  auto methods = std::make_shared<std::string>("icp,gicp,ndt,direct");
  auto submaps = std::make_shared<std::string>("raycast,radius,whole");
  auto backends = std::make_shared<std::string>("cpu");
  auto no_plots = std::make_shared<bool>(false);
  auto* cmd = app.add_subcommand("compare", "Run the localization matrix (methods x submaps x backends): compare.md + plots");
  vdbloc::cli::addInputOptions(cmd, *a);
  cmd->add_option("--out", *out, "Output folder")->required();
  cmd->add_option("--methods", *methods, "Comma-separated registration methods")->capture_default_str();
  cmd->add_option("--submaps", *submaps, "Comma-separated submap modes")->capture_default_str();
  cmd->add_option("--backends", *backends, "Comma-separated backends (cpu, cuda, vulkan; 'all' = every available one)")
      ->capture_default_str();
  cmd->add_flag("--no-plots", *no_plots, "Skip the PNG plots");
  cmd->callback([=] {
    using namespace vdbloc;
    auto base = cli::resolveInputs(*a);
    base.progress = false;
    cli::MatrixSpec spec;
    spec.methods = cli::splitList(*methods);
    spec.submaps = cli::splitList(*submaps);
    if (*backends == "all") {
      spec.backends = {"cpu"};
      if (cudaStatus().available) spec.backends.push_back("cuda");
      if (vulkanStatus(false).available) spec.backends.push_back("vulkan");
    } else {
      spec.backends = cli::splitList(*backends);
    }
    spec.plots = !*no_plots;
    const auto res = cli::runMatrix(base, spec, *out);
    std::cout << cli::markdownTable(res["rows"]);
    std::cout << "table: " << *out << "/compare.md\n";
    for (const auto& p : res["plots"]) std::cout << "plot: " << p.get<std::string>() << "\n";
  });
}
VDBLOC_REGISTER_COMMAND("compare", setup);

}  // namespace
