// Parity of the Vulkan registration hot paths (lavapipe in CI) with the CPU reference:
// correspondences, NDT score/gradient/Hessian, and final poses (checks shared with CUDA).
#include "registration_gpu_parity.hpp"
#include "test_support.hpp"

using namespace vdbloc;
using namespace vdbloc::test::reg_parity;

TEST(RegistrationVulkan, NdtScoreGradientHessianMatchCpu) {
  VDBLOC_REQUIRE_VULKAN();
  expectNdtParity(Backend::Vulkan);
}

TEST(RegistrationVulkan, CorrespondencesMatchCpuKdTree) {
  VDBLOC_REQUIRE_VULKAN();
  expectCorrespondenceParity(Backend::Vulkan);
}

TEST(RegistrationVulkan, FinalPoseMatchesCpu) {
  VDBLOC_REQUIRE_VULKAN();
  expectFinalPoseParity(Backend::Vulkan);
}

TEST(RegistrationVulkan, RetargetGivesTheResultOfAFreshTarget) {
  VDBLOC_REQUIRE_VULKAN();
  expectRetargetMatchesFresh(Backend::Vulkan);
}
