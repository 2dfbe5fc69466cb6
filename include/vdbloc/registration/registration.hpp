/// @file registration.hpp
/// @brief Scan matching: ICP (point-to-point, point-to-plane), GICP, NDT and direct registration
/// against a distance field (level set), on the CPU with GPU hot paths.
///
/// Conventions (docs/architecture.md): the result is `T_target_source` (p_target = T * p_source).
/// The optimiser perturbs on the right, T <- T * exp(delta), with the twist
/// delta = (tx, ty, tz, rx, ry, rz) expressed in the *source* frame; the Hessian, the covariance,
/// the DOF mask and the degeneracy directions all use that order and frame.
///
/// Usage (the target structures are built once and reused for many sources):
/// @code
///   vdbloc::RegistrationSettings s; s.method = vdbloc::RegistrationMethod::Ndt;
///   vdbloc::Registration reg(s);
///   reg.setTarget(map_cloud);                 // voxel Gaussians / kd-tree / covariances, once
///   for (auto& scan : scans) {
///     auto r = reg.align(scan, T_guess);      // never throws for non-convergence
///     if (r.converged && !r.degeneracy.degenerate) T_guess = r.T_target_source;
///   }
/// @endcode
#pragma once

#include <Eigen/Core>
#include <array>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/registration/distance_field.hpp"

namespace vdbloc {

/// Registration method.
enum class RegistrationMethod {
  Icp,       ///< point-to-point ICP (nearest neighbour correspondences)
  IcpPlane,  ///< point-to-plane ICP (target normals from k neighbours)
  Gicp,      ///< generalized ICP (plane-regularised covariances on both clouds)
  Ndt,       ///< normal distributions transform (voxel Gaussians, Magnusson score, Newton/LM)
  Direct,    ///< direct alignment to a distance field (level set): residual = interpolated distance
};
/// Parses "icp", "icp-plane", "gicp", "ndt", "direct" (case-insensitive). Throws InvalidInput.
RegistrationMethod parseRegistrationMethod(std::string_view name);
const char* toString(RegistrationMethod m) noexcept;

/// Robust loss applied to the residual norm (scale in metres, or Mahalanobis units for GICP).
enum class RobustKernel { None, Huber, Cauchy, Tukey };
/// Parses "none", "huber", "cauchy", "tukey" (case-insensitive). Throws InvalidInput.
RobustKernel parseRobustKernel(std::string_view name);
const char* toString(RobustKernel k) noexcept;

/// NDT neighbourhood: which voxels score a point.
enum class NdtNeighbors {
  Direct1,   ///< the voxel containing the point (as PCL/Autoware DIRECT1)
  Direct7,   ///< that voxel and its 6 face neighbours (Autoware DIRECT7)
  Direct27,  ///< the 3x3x3 block
};

/// Degrees of freedom that the optimiser may change, in twist order (tx, ty, tz, rx, ry, rz),
/// source frame. Locked components are held at their initial value.
struct DofMask {
  std::array<bool, 6> free{{true, true, true, true, true, true}};
  static DofMask all() { return {}; }
  /// Ground vehicle: x, y and yaw only.
  static DofMask planar() { return DofMask{{{true, true, false, false, false, true}}}; }
  int count() const noexcept {
    int n = 0;
    for (bool b : free) n += b ? 1 : 0;
    return n;
  }
  bool isAll() const noexcept { return count() == 6; }
};

/// Settings of every method (fields not used by a method are ignored). YAML keys = field names.
struct RegistrationSettings {
  RegistrationMethod method = RegistrationMethod::Gicp;  ///< algorithm
  Backend backend = Backend::Cpu;  ///< cpu | cuda | vulkan | auto (GPU paths: correspondences, NDT scoring)
  int num_threads = 0;             ///< CPU threads for the reductions; 0 = TBB default

  // --- optimisation and convergence --------------------------------------------------------
  int max_iterations = 64;                           ///< outer iterations (correspondence updates / Newton steps)
  double translation_eps_m = 1e-4;                   ///< converged when |delta t| < this ...
  double rotation_eps_rad = 0.1 * 3.14159265358979 / 180.0;  ///< ... and |delta r| < this
  double lm_initial_lambda = 1e-4;                   ///< damping: Gauss-Newton (ICP-like) H + lambda diag(H); LM (NDT/direct) start, times max diag(H)
  int lm_max_inner_iterations = 8;                   ///< LM retries with larger lambda per iteration
  DofMask dof;                                       ///< optimised degrees of freedom

  // --- correspondences (ICP / GICP) --------------------------------------------------------
  double max_correspondence_distance_m = 1.0;  ///< pairs farther apart are rejected
  int num_neighbors = 10;                      ///< k for GICP covariances and point-to-plane normals
  double gicp_plane_epsilon = 1e-3;            ///< GICP covariance eigenvalues are set to (1, 1, eps)

  // --- robust kernel -----------------------------------------------------------------------
  RobustKernel robust_kernel = RobustKernel::None;  ///< applied to every residual
  double robust_scale = 0.5;                        ///< kernel width [m] (Mahalanobis units for GICP)

  // --- NDT ---------------------------------------------------------------------------------
  double ndt_resolution_m = 1.0;             ///< voxel edge of the Gaussians
  std::vector<double> ndt_resolutions_m;     ///< coarse-to-fine schedule, e.g. {4, 2, 1}; empty = {ndt_resolution_m}
  double ndt_outlier_ratio = 0.55;           ///< Magnusson's mixture outlier ratio (PCL default)
  int ndt_min_points_per_voxel = 6;          ///< voxels with fewer points are dropped (PCL uses 6)
  double ndt_covariance_min_eigen_ratio = 0.01;  ///< covariance eigenvalues are clamped to >= ratio * max
  NdtNeighbors ndt_neighbors = NdtNeighbors::Direct27;  ///< voxels that score each point (27: smoothest score); the result is this score's optimum
  /// CPU and CUDA: at each resolution, first converge on the DIRECT1 score (the containing voxel
  /// only: about 1 instead of 6-7 Gaussians per point, so each evaluation is 3-4x cheaper) to 10x /
  /// 3x the translation / rotation eps, then refine on the `ndt_neighbors` score with the
  /// configured eps; only the final refinement decides the pose. Vulkan skips this stage.
  bool ndt_direct1_warm_start = true;

  // --- direct (distance field) -------------------------------------------------------------
  double direct_max_distance_m = 0.5;  ///< points whose |distance| exceeds this are outliers

  // --- reporting ---------------------------------------------------------------------------
  /// Degenerate when an eigenvalue of the scaled Hessian is below this fraction of the largest
  /// (rotation scaled by the source's RMS radius so both blocks are in m^-2 units).
  double degeneracy_ratio = 1e-3;
};

/// Weak directions of the problem: eigen-decomposition of the geometric (point-to-plane)
/// information sum (n^T J)^T (n^T J) over the inliers (n = target normal, voxel normal or field
/// gradient; independent of the method weighting, which for GICP/NDT would hide flat directions),
/// with the rotation block
/// scaled by `rotation_scale_m` (H_s = S H S, S = diag(1,1,1,1/L,1/L,1/L)).
struct DegeneracyReport {
  Eigen::Matrix<double, 6, 1> eigenvalues = Eigen::Matrix<double, 6, 1>::Zero();  ///< ascending
  Eigen::Matrix<double, 6, 6> eigenvectors = Eigen::Matrix<double, 6, 6>::Zero(); ///< columns, scaled twist coords
  std::vector<Eigen::Matrix<double, 6, 1>> weak_directions;  ///< eigenvectors below the threshold (unit, scaled coords)
  double condition_ratio = 0.0;   ///< smallest / largest eigenvalue over the free DOFs
  double rotation_scale_m = 1.0;  ///< L
  int num_free = 6;               ///< free DOFs; eigenvalues[0..num_free) are valid, the rest 0
  bool degenerate = false;        ///< some free direction is below degeneracy_ratio
};

/// Outcome of one alignment. Non-convergence is data (converged = false), never an exception.
struct RegistrationResult {
  Pose3 T_target_source = Pose3::Identity();  ///< estimate (p_target = T * p_source)
  bool converged = false;       ///< increments fell below the eps before max_iterations
  int iterations = 0;           ///< outer iterations performed
  std::size_t num_source_points = 0;  ///< source points used
  std::size_t num_inliers = 0;  ///< source points with a valid correspondence / voxel / distance at the end
  double inlier_ratio = 0.0;    ///< num_inliers / num_source_points
  double fitness = 0.0;         ///< final cost (sum of robust costs; NDT: -score)
  double rmse = 0.0;            ///< RMS residual over inliers [m] (GICP: Euclidean; NDT: to the containing voxel's mean)
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();  ///< Hessian at the estimate (twist order)
  Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();  ///< gradient at the estimate
  /// Covariance of the twist: inverse of the Gauss-Newton Hessian times the residual variance
  /// (sum r^2 / (m - dof)); locked DOFs have zero rows/columns.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  DegeneracyReport degeneracy;               ///< weak directions
  std::map<std::string, double> milliseconds;  ///< per stage, e.g. "target", "source", "optimize", "total"
  Backend backend = Backend::Cpu;            ///< backend that ran the hot paths
  RegistrationMethod method = RegistrationMethod::Gicp;  ///< method that ran
};

/// One registration problem with a reusable target. setTarget() builds what the method needs
/// (kd-tree, normals, covariances, NDT voxel Gaussians per resolution, GPU-resident copies) once;
/// align() may then be called many times with different sources and initial guesses.
/// align() is const and thread-safe for the CPU backend.
class Registration {
public:
  explicit Registration(const RegistrationSettings& settings = {});
  ~Registration();
  Registration(Registration&&) noexcept;
  Registration& operator=(Registration&&) noexcept;

  const RegistrationSettings& settings() const noexcept;
  /// Changes the settings; target structures are rebuilt lazily if a target-side setting changed.
  void setSettings(const RegistrationSettings& settings);

  /// Sets a point-cloud target (all methods but Direct). Throws InvalidInput for an empty cloud,
  /// NaN/Inf points, too few points (< 5 for ICP, < num_neighbors+1 for GICP/plane), or an NDT
  /// target with fewer than 3 valid voxels at some resolution.
  void setTarget(const PointCloud& target);
  /// Sets a distance-field target (Direct). The field must outlive this object's use.
  void setTarget(std::shared_ptr<const DistanceField> field);
  bool hasTarget() const noexcept;
  /// Milliseconds spent building the current target structures.
  double targetBuildMilliseconds() const noexcept;

  /// Aligns `source` to the target starting from `T_init` (T_target_source guess).
  /// Throws InvalidInput for an empty source, NaN/Inf points or fewer than 3 points, and when no
  /// target is set (or the target kind does not fit the method).
  RegistrationResult align(const PointCloud& source, const Pose3& T_init = Pose3::Identity()) const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One-shot convenience: builds the target and aligns once.
RegistrationResult registerPointClouds(const PointCloud& source, const PointCloud& target,
                                       const RegistrationSettings& settings = {},
                                       const Pose3& T_init = Pose3::Identity());

/// Reads settings from YAML (keys = field names; method/backend/robust_kernel/ndt_neighbors as
/// strings, dof as a list of 6 booleans or "planar"/"all"). Unknown keys -> ConfigError.
RegistrationSettings loadRegistrationSettings(const std::string& yaml_path,
                                              const RegistrationSettings& defaults = {});

}  // namespace vdbloc
