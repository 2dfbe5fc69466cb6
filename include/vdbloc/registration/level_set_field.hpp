/// @file level_set_field.hpp
/// @brief The NanoVDB level-set map (map/level_set_map.hpp) as a DistanceField for the direct
/// registration method: distance = LevelSetMap::sampleDistance (unsigned distance to the surface,
/// trilinear), gradient from the grid; points outside the narrow band are outliers.
#pragma once

#include <memory>

#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/registration/distance_field.hpp"

namespace vdbloc {

class LevelSetDistanceField final : public DistanceField {
public:
  /// The map is shared (cheap copy).
  explicit LevelSetDistanceField(LevelSetMap map);
  bool sample(const Eigen::Vector3f& p, float& distance, Eigen::Vector3f& gradient) const override;
  float maxDistance() const override;
  const LevelSetMap& map() const noexcept { return map_; }

private:
  LevelSetMap map_;
  float max_d_ = 0.f;
};

}  // namespace vdbloc
