#include <cctype>
#include <filesystem>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/localization/localizer.hpp"
#include "vdbloc/map/level_set_map.hpp"

namespace vdbloc {

LocalizationMap LocalizationMap::fromPoints(PointCloud points, bool build_level_set, double voxel_m,
                                            const std::string& source) {
  if (points.empty()) throw InvalidInput((source.empty() ? "LocalizationMap" : source) + ": the map cloud is empty");
  LocalizationMap m;
  if (build_level_set) {
    LevelSetBuildSettings s;
    s.voxel_m = voxel_m;
    s.source = source;  // the build's errors about the cloud (a wrong unit, no finite point) name the file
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
  return fromPoints(std::move(pts), build_level_set, voxel_m, path);
}

}  // namespace vdbloc
