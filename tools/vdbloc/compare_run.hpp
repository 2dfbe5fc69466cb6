// The experiment matrix (methods x submaps x backends) shared by `vdbloc compare` and `vdbloc demo`.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "localize_run.hpp"

namespace vdbloc::cli {

struct MatrixSpec {
  std::vector<std::string> methods{"icp", "gicp", "ndt", "direct"};
  std::vector<std::string> submaps{"raycast", "radius", "whole"};
  std::vector<std::string> backends{"cpu"};
  bool plots = true;
};

/// Runs every combination (direct runs once per backend: it registers against the level set, not
/// a submap) into out/<method>_<submap>_<backend>/, then writes out/compare.md, out/compare.json
/// and (with plots) out/plots/*.png. Returns compare.json's object ({"rows": [...], "plots": [...]}).
nlohmann::json runMatrix(const LocalizeRunOptions& base, const MatrixSpec& spec, const std::string& out);

/// The Markdown table of compare.json's rows.
std::string markdownTable(const nlohmann::json& rows);

/// Finds tools/plot_localization.py ($VDBLOC_TOOLS_DIR, next to the build tree, install share).
std::string findPlotScript();

/// Splits "a,b,c".
std::vector<std::string> splitList(const std::string& s);

}  // namespace vdbloc::cli
