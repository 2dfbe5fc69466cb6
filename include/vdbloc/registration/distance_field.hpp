/// @file distance_field.hpp
/// @brief Abstract signed-distance field used by the direct registration method.
#pragma once

#include <Eigen/Core>
#include <memory>

namespace vdbloc {

/// A signed distance field in the target frame: value and spatial gradient at a point.
/// Implementations: analytic shapes (tests), the NanoVDB level-set map (map/level_set_map.hpp).
class DistanceField {
public:
  virtual ~DistanceField() = default;
  /// Signed distance [m] at p (target frame) and its gradient (unit-ish normal).
  /// Returns false when p is outside the field's narrow band / domain (the point is then an outlier).
  virtual bool sample(const Eigen::Vector3f& p, float& distance, Eigen::Vector3f& gradient) const = 0;
  /// Largest |distance| the field represents (narrow-band half width) [m].
  virtual float maxDistance() const = 0;
};

/// Sphere of radius r at c (for tests): d = |p - c| - r.
class SphereDistanceField final : public DistanceField {
public:
  SphereDistanceField(const Eigen::Vector3f& center, float radius, float band = 1e9f)
      : c_(center), r_(radius), band_(band) {}
  bool sample(const Eigen::Vector3f& p, float& d, Eigen::Vector3f& g) const override;
  float maxDistance() const override { return band_; }

private:
  Eigen::Vector3f c_;
  float r_, band_;
};

/// Axis-aligned box (hollow room surface, inside negative) for tests: exact SDF of a box.
class BoxDistanceField final : public DistanceField {
public:
  BoxDistanceField(const Eigen::Vector3f& center, const Eigen::Vector3f& half_extent, float band = 1e9f)
      : c_(center), h_(half_extent), band_(band) {}
  bool sample(const Eigen::Vector3f& p, float& d, Eigen::Vector3f& g) const override;
  float maxDistance() const override { return band_; }

private:
  Eigen::Vector3f c_, h_;
  float band_;
};

}  // namespace vdbloc
