#include <cctype>
#include <filesystem>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/localization/localizer.hpp"
#include "vdbloc/map/level_set_map.hpp"

namespace vdbloc {

LocalizationMap LocalizationMap::fromPoints(PointCloud points, bool build_level_set, double voxel_m) {
  if (points.empty()) throw InvalidInput("LocalizationMap: the map cloud is empty");
  LocalizationMap m;
  if (build_level_set) {
    LevelSetBuildSettings s;
    s.voxel_m = voxel_m;
    // Surfels denser than the voxel add build time, not accuracy: thin to the voxel first.
    m.level_set = std::make_shared<const LevelSetMap>(LevelSetMap::build(voxelDownsample(points, voxel_m), s));
  }
  m.points = std::move(points);
  m.points.frame_id = "map";
  return m;
}

LocalizationMap LocalizationMap::load(const std::string& path, bool build_level_set, double voxel_m) {
  if (!std::filesystem::exists(path)) throw IoError(path, "map file not found");
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".nvdb") {
    LocalizationMap m;
    auto ls = std::make_shared<const LevelSetMap>(LevelSetMap::load(path));
    if (ls->empty() || ls->points().empty()) throw IoError(path, "level-set map holds no map points");
    m.points = ls->points();
    m.points.frame_id = "map";
    m.level_set = std::move(ls);
    return m;
  }
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Drop;
  o.read_attributes = false;
  PointCloud pts = readPointCloud(path, o);
  try {
    return fromPoints(std::move(pts), build_level_set, voxel_m);
  } catch (const InvalidInput& e) {
    // the level-set build does not know the file: name it (a cloud in millimetres, no finite points)
    const std::string m = e.what();
    const std::string prefix = "LevelSetMap::build";
    throw InvalidInput(path + ": " + (m.rfind(prefix, 0) == 0 ? m.substr(prefix.size() + 2) : m));
  }
}

}  // namespace vdbloc
