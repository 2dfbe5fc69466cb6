// Internal: GPU hot paths of the registration module (CUDA and Vulkan), behind one interface.
// The target (points for correspondences, NDT voxel Gaussians + voxel table) is uploaded once per
// Registration target and stays resident; each call uploads only the source (once per source)
// and returns correspondences or the reduced NDT normal equations.
#pragma once

#include <memory>
#include <vector>

#include "registration/reg_internal.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/registration/registration.hpp"

namespace vdbloc::reg {

struct GpuTargetData {
  const std::vector<Eigen::Vector4f>* points = nullptr;
  const std::vector<NdtLevel>* ndt = nullptr;
  double max_correspondence_distance_m = 1.0;
};

/// A target resident on a device.
class GpuTarget {
public:
  virtual ~GpuTarget() = default;
  virtual Backend backend() const = 0;
  virtual void correspondences(const std::vector<Eigen::Vector4f>& src, const Pose3& T, double max_dist,
                               std::vector<int>& corr) = 0;
  virtual kern::LinearSystem<double> ndtLinearize(int level, const std::vector<Eigen::Vector4f>& src, const Pose3& T,
                                                  int neighbor_mode, bool hessian) = 0;
};

/// Uploads the target. Throws BackendUnavailable when the backend is not built.
std::shared_ptr<GpuTarget> makeGpuTarget(Backend b, const GpuTargetData& data);

inline void gpuCorrespondences(GpuTarget& g, const std::vector<Eigen::Vector4f>& src, const Pose3& T, double max_dist,
                               std::vector<int>& corr) {
  g.correspondences(src, T, max_dist, corr);
}
inline kern::LinearSystem<double> gpuNdtLinearize(GpuTarget& g, int level, const std::vector<Eigen::Vector4f>& src,
                                                  const Pose3& T, const RegistrationSettings& s, bool hessian) {
  return g.ndtLinearize(level, src, T, static_cast<int>(s.ndt_neighbors), hessian);
}

// CPU NDT reference (host/registration/ndt_cpu.cpp)
kern::LinearSystem<double> ndtLinearizeCpu(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T,
                                           int neighbor_mode, bool hessian);
/// Gauss-Newton point-to-distribution system over the containing voxels (covariance estimate).
kern::LinearSystem<double> ndtGaussNewtonCpu(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T);
std::size_t ndtInlierCount(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T);

}  // namespace vdbloc::reg
