// The three backends are wired: one transform kernel, shared math, parity CPU vs Vulkan (lavapipe).
#include <random>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"

using namespace vdbloc;

namespace {
PointCloud randomCloud(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-50.f, 50.f);
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) c.push_back({u(rng), u(rng), u(rng)});
  return c;
}
}  // namespace

TEST(Transform, CpuMatchesEigenDouble) {
  const PointCloud c = randomCloud(1000, 1);
  const Pose3 T = poseFromXYZRPY(1.5, -2.0, 0.3, 0.1, -0.2, 2.5);
  const PointCloud out = transformCloud(c, T, Backend::Cpu);
  ASSERT_EQ(out.size(), c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector3d ref = T * c.point(i).cast<double>();
    EXPECT_NEAR((out.point(i).cast<double>() - ref).norm(), 0.0, 1e-4);
    EXPECT_EQ(out.points[i].w(), 1.0f);
  }
}

TEST(Transform, NormalsRotateOnly) {
  PointCloud c;
  c.push_back({1, 0, 0});
  c.normals.push_back({1, 0, 0, 0});
  const PointCloud out = transformCloud(c, poseFromXYZRPY(5, 5, 5, 0, 0, M_PI / 2));
  EXPECT_NEAR(out.normals[0].y(), 1.0f, 1e-6);
  EXPECT_NEAR(out.points[0].x(), 5.0f, 1e-5);
  EXPECT_NEAR(out.points[0].y(), 6.0f, 1e-5);
}

TEST(Backend, ParseAndNames) {
  EXPECT_EQ(parseBackend("CPU"), Backend::Cpu);
  EXPECT_EQ(parseBackend("vulkan"), Backend::Vulkan);
  EXPECT_THROW(parseBackend("opencl"), InvalidInput);
  EXPECT_STREQ(toString(Backend::Cuda), "cuda");
  EXPECT_NE(resolveBackend(Backend::Auto), Backend::Auto);
}

TEST(Backend, AbsentCudaGivesClearError) {
  if (cudaStatus().available) GTEST_SKIP() << "a CUDA device is present";
  try {
    PointCloud c = randomCloud(4, 2);
    transformCloud(c, Pose3::Identity(), Backend::Cuda);
    FAIL() << "expected BackendUnavailable";
  } catch (const BackendUnavailable& e) {
    EXPECT_NE(std::string(e.what()).find("cuda"), std::string::npos) << e.what();
  }
}

// Tolerance: both sides evaluate the same float expression in the same order; lavapipe's LLVM may
// contract to FMA, which changes the last bit. 1e-5 relative on coordinates up to 50 m is 2 ulp.
constexpr float kTransformParityTolM = 5e-4f;

TEST(TransformVulkan, ParityWithCpuOnLavapipe) {
  VDBLOC_REQUIRE_VULKAN();
  const PointCloud c = randomCloud(100000, 3);
  const Pose3 T = poseFromXYZRPY(-3.0, 7.0, 1.0, 0.3, 0.2, -1.0);
  const PointCloud cpu = transformCloud(c, T, Backend::Cpu);
  const PointCloud vk = transformCloud(c, T, Backend::Vulkan);
  ASSERT_EQ(cpu.size(), vk.size());
  float max_err = 0;
  for (std::size_t i = 0; i < c.size(); ++i) max_err = std::max(max_err, (cpu.points[i] - vk.points[i]).cwiseAbs().maxCoeff());
  EXPECT_LE(max_err, kTransformParityTolM);
}

TEST(Backend, AbsentVulkanGivesClearError) {
  const BackendStatus s = vulkanStatus(true);
  if (s.available) GTEST_SKIP() << "a Vulkan device is present: " << s.device;
  try {
    PointCloud c = randomCloud(4, 2);
    transformCloud(c, Pose3::Identity(), Backend::Vulkan);
    FAIL() << "expected BackendUnavailable";
  } catch (const BackendUnavailable& e) {
    EXPECT_NE(std::string(e.what()).find("vulkan"), std::string::npos) << e.what();
    if (!s.compiled) {
      EXPECT_NE(std::string(e.what()).find("built without Vulkan"), std::string::npos) << e.what();
    }
  }
}

TEST(Backend, AutoNeverPicksAnAbsentBackend) {
  const Backend b = resolveBackend(Backend::Auto);
  if (b == Backend::Cuda) {
    EXPECT_TRUE(cudaStatus().available);
  }
  if (b == Backend::Vulkan) {
    EXPECT_TRUE(vulkanStatus(false).available);
    EXPECT_FALSE(vulkanStatus(false).cpu_device) << "auto must not pick lavapipe";
  }
  PointCloud c = randomCloud(16, 4);
  EXPECT_NO_THROW(transformCloud(c, Pose3::Identity(), Backend::Auto));
}
