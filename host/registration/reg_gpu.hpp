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
  const std::vector<Eigen::Vector3d>* normals = nullptr;  ///< target normals (point-to-plane), optional
  const std::vector<Eigen::Matrix3d>* covs = nullptr;     ///< target GICP covariances, optional
};

/// A target resident on a device.
class GpuTarget {
public:
  virtual ~GpuTarget() = default;
  virtual Backend backend() const = 0;
  /// Replaces the resident target with d's, keeping the device resources (stream, buffers).
  /// false: not supported (the caller makes a new GpuTarget).
  virtual bool retarget(const GpuTargetData& /*d*/) { return false; }
  /// Uploads the source once per alignment; the calls below use it.
  virtual void setSource(const std::vector<Eigen::Vector4f>& src) = 0;
  /// Exact nearest target point within max_dist of T * src[i], or -1.
  virtual void correspondences(const Pose3& T, double max_dist, std::vector<int>& corr) = 0;
  /// NDT score (e), gradient (b), Hessian (H, if hessian) and inliers at T for NDT level `level`
  /// with the level's precomputed neighbourhood lists.
  virtual kern::LinearSystem<double> ndtLinearize(int level, const Pose3& T, bool hessian) = 0;
  /// The same on the voxel containing each point only (NdtNeighbors::Direct1, the CPU's warm
  /// stage: ndtLinearizeCpu with neighbor_mode Direct1). Only backends that return true from
  /// hasNdtDirect1() implement it; the others skip the warm stage.
  virtual bool hasNdtDirect1() const { return false; }
  virtual kern::LinearSystem<double> ndtLinearizeDirect1(int /*level*/, const Pose3& /*T*/, bool /*hessian*/) {
    return {};
  }
  /// Fused nearest neighbour + ICP/plane/GICP factor + reduction on the device (mode 0 icp,
  /// 1 point-to-plane, 2 GICP; GICP needs setSourceCovariances or computeSourceCovariances). The
  /// correspondences stay on the device (lastCorrespondences downloads them). Only backends that
  /// return true from hasFusedLinearize() implement it.
  virtual bool hasFusedLinearize() const { return false; }
  virtual void setSourceCovariances(const std::vector<Eigen::Matrix3d>&) {}
  virtual kern::LinearSystem<double> icpLinearize(int /*mode*/, const Pose3& /*T*/, double /*max_dist*/, int /*robust*/,
                                                  double /*scale*/) {
    return {};
  }
  /// Correspondences of the last icpLinearize (target index or -1 per source point).
  virtual void lastCorrespondences(std::vector<int>& corr) { corr.clear(); }
  /// GICP covariances of the source computed on the device: the exact k nearest source points of
  /// each source point (itself included, as the CPU kd-tree), kern::neighborCovariance with plane
  /// regularisation eps; kept resident for icpLinearize. false: not available on this backend
  /// (the caller computes them on the CPU and calls setSourceCovariances).
  virtual bool computeSourceCovariances(int /*k*/, double /*eps*/) { return false; }
  /// Downloads the source covariances in use (tests).
  virtual void sourceCovariances(std::vector<Eigen::Matrix3d>& c) { c.clear(); }
  /// NDT report at T on the device: the Gauss-Newton point-to-distribution system over the
  /// containing voxels (ndtGaussNewtonCpu's math) and the geometric point-to-plane information
  /// (voxel normals) of the same points. false: not available (the caller does it on the CPU).
  virtual bool ndtReport(int /*level*/, const Pose3& /*T*/, kern::LinearSystem<double>& /*gn*/,
                         Eigen::Matrix<double, 6, 6>& /*H_geo*/) {
    return false;
  }
  /// Geometric point-to-plane information sum J^T n n^T J at T over the correspondences of the
  /// last icpLinearize (target normals). false: not available.
  virtual bool icpGeometricInformation(const Pose3& /*T*/, Eigen::Matrix<double, 6, 6>& /*H_geo*/) { return false; }
};

/// Uploads the target. Throws BackendUnavailable when the backend is not built.
std::shared_ptr<GpuTarget> makeGpuTarget(Backend b, const GpuTargetData& data);

/// Sums per-workgroup float records (32 floats: H upper triangle 21, b 6, e, inliers) in double.
inline kern::LinearSystem<double> sumPartials(const std::vector<float>& rec, std::size_t groups) {
  kern::LinearSystem<double> s;
  for (std::size_t g = 0; g < groups; ++g) {
    const float* r = rec.data() + 32 * g;
    int t = 0;
    for (int a = 0; a < 6; ++a)
      for (int b = a; b < 6; ++b) {
        s.H(a, b) += r[t];
        if (a != b) s.H(b, a) += r[t];
        ++t;
      }
    for (int a = 0; a < 6; ++a) s.b(a) += r[21 + a];
    s.e += r[27];
    s.inliers += static_cast<long>(r[28] + 0.5f);
    s.r2 += r[29];
    s.r2_euclid += r[30];
  }
  return s;
}
/// Row-major [R | t] in float.
inline void rigidRows(const Pose3& T, float* m12) {
  const Eigen::Matrix4d M = T.matrix();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) m12[i * 4 + j] = static_cast<float>(M(i, j));
}

// CPU NDT reference (host/registration/ndt_cpu.cpp)
kern::LinearSystem<double> ndtLinearizeCpu(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T,
                                           int neighbor_mode, bool hessian);
/// Gauss-Newton point-to-distribution system over the containing voxels (covariance estimate).
kern::LinearSystem<double> ndtGaussNewtonCpu(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T);
std::size_t ndtInlierCount(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T);

}  // namespace vdbloc::reg
