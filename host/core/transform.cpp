#include "vdbloc/core/transform.hpp"

#include <tbb/parallel_for.h>

#include "vdbloc/core/errors.hpp"
#if VDBLOC_WITH_CUDA
#include "cuda/cuda_api.hpp"
#endif
#if VDBLOC_WITH_VULKAN
#include "vulkan/ops.hpp"
#endif

namespace vdbloc {

kern::Rigid3f toRigid3f(const Pose3& T) {
  kern::Rigid3f r;
  const Eigen::Matrix4d M = T.matrix();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) r.m[i * 4 + j] = static_cast<float>(M(i, j));
  return r;
}

Backend transformPoints(const Eigen::Vector4f* in, Eigen::Vector4f* out, std::size_t n, const Pose3& T,
                        Backend backend) {
  const Backend b = resolveBackend(backend);
  const kern::Rigid3f R = toRigid3f(T);
  if (n == 0) return b;
  switch (b) {
    case Backend::Cuda:
#if VDBLOC_WITH_CUDA
      cuda::transformPoints(in->data(), out->data(), n, R.m);
      return b;
#else
      break;
#endif
    case Backend::Vulkan:
#if VDBLOC_WITH_VULKAN
      vk::transformPoints(in->data(), out->data(), n, R);
      return b;
#else
      break;
#endif
    default:
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) kern::transformPoint(R, in[i].data(), out[i].data());
      });
      return b;
  }
  throw BackendUnavailable(std::string("transformPoints: backend '") + toString(b) + "' not built");
}

PointCloud transformCloud(const PointCloud& cloud, const Pose3& T, Backend backend) {
  PointCloud out = cloud;
  transformPoints(cloud.points.data(), out.points.data(), cloud.size(), T, backend);
  if (cloud.hasNormals()) {
    const Eigen::Matrix3f R = T.rotation().cast<float>();
    for (std::size_t i = 0; i < cloud.size(); ++i) out.normals[i].head<3>() = R * cloud.normals[i].head<3>();
  }
  return out;
}

}  // namespace vdbloc
