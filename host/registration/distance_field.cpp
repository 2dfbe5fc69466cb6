#include "vdbloc/registration/distance_field.hpp"

#include <cmath>

namespace vdbloc {

bool SphereDistanceField::sample(const Eigen::Vector3f& p, float& d, Eigen::Vector3f& g) const {
  const Eigen::Vector3f v = p - c_;
  const float n = v.norm();
  d = n - r_;
  if (!(std::abs(d) <= band_)) return false;
  g = n > 1e-12f ? Eigen::Vector3f(v / n) : Eigen::Vector3f::UnitZ();
  return true;
}

bool BoxDistanceField::sample(const Eigen::Vector3f& p, float& d, Eigen::Vector3f& g) const {
  const Eigen::Vector3f v = p - c_;
  const Eigen::Vector3f s(v.x() < 0 ? -1.f : 1.f, v.y() < 0 ? -1.f : 1.f, v.z() < 0 ? -1.f : 1.f);
  const Eigen::Vector3f q = v.cwiseAbs() - h_;
  const Eigen::Vector3f qp = q.cwiseMax(0.f);
  const float outside = qp.norm();
  int axis = 0;
  const float qmax = q.maxCoeff(&axis);
  if (outside > 0.f) {
    d = outside;
    g = s.cwiseProduct(qp) / outside;
  } else {
    d = qmax;
    g = Eigen::Vector3f::Zero();
    g[axis] = s[axis];
  }
  return std::abs(d) <= band_;
}

}  // namespace vdbloc
