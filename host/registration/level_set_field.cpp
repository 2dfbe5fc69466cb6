#include "vdbloc/registration/level_set_field.hpp"

#include "vdbloc/core/errors.hpp"

namespace vdbloc {

LevelSetDistanceField::LevelSetDistanceField(LevelSetMap map) : map_(std::move(map)) {
  if (map_.empty()) throw InvalidInput("registration: the level-set map is empty");
  // sampleDistance returns bandWidth() + w outside the band: anything at or beyond is no data
  max_d_ = static_cast<float>(map_.bandWidth() + map_.halfThickness());
}

bool LevelSetDistanceField::sample(const Eigen::Vector3f& p, float& distance, Eigen::Vector3f& gradient) const {
  if (!map_.inBand(p)) return false;
  distance = map_.sampleDistance(p, &gradient);
  return distance < max_d_ && gradient.allFinite() && gradient.squaredNorm() > 0.f;
}

float LevelSetDistanceField::maxDistance() const { return max_d_; }

}  // namespace vdbloc
