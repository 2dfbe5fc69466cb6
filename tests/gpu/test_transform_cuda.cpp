// CUDA parity for the transform kernel (label cuda; runs on the GPU machine).
#include <gtest/gtest.h>

#include <random>

#include "vdbloc/core/transform.hpp"

using namespace vdbloc;

// CUDA contracts a*b+c to FMA; the CPU path does not. 1e-4 m on coordinates up to 50 m.
constexpr float kCudaTransformTolM = 1e-4f;

TEST(TransformCuda, ParityWithCpu) {
  if (!cudaStatus().available) GTEST_SKIP() << cudaStatus().reason;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-50.f, 50.f);
  PointCloud c;
  for (int i = 0; i < 1000000; ++i) c.push_back({u(rng), u(rng), u(rng)});
  const Pose3 T = poseFromXYZRPY(-3.0, 7.0, 1.0, 0.3, 0.2, -1.0);
  const PointCloud a = transformCloud(c, T, Backend::Cpu);
  const PointCloud b = transformCloud(c, T, Backend::Cuda);
  float max_err = 0;
  for (std::size_t i = 0; i < c.size(); ++i) max_err = std::max(max_err, (a.points[i] - b.points[i]).cwiseAbs().maxCoeff());
  EXPECT_LE(max_err, kCudaTransformTolM);
}
