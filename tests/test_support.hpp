// Shared helpers for the test suite.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <iterator>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <unistd.h>

#include "data_dir.hpp"
#include "vdbloc/core/backend.hpp"

namespace vdbloc::test {

// Defined in test_paths.cpp (the only test object that carries build-tree paths).
const char* configuredDataDir();
const char* configuredBinaryDir();
const char* configuredSourceDir();

/// ../shared/data (or $VDBLOC_DATA_DIR: data_dir.hpp).
inline std::filesystem::path dataDir() { return dataDirOr(configuredDataDir()); }

/// True when running under CI (CI=true), where the real data must be present.
inline bool inCI() {
  const char* e = std::getenv("CI");
  return e && std::string(e) == "true";
}

/// Path of the vdbloc CLI built with the tests.
inline std::string cliPath() {
  if (const char* e = std::getenv("VDBLOC_CLI")) return e;
  return std::string(configuredBinaryDir()) + "/tools/vdbloc";
}

/// A fresh scratch directory under the build tree.
inline std::filesystem::path scratchDir(const std::string& name) {
  auto p = std::filesystem::temp_directory_path() / ("vdbloc_test_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

/// Result of running the vdbloc CLI.
struct CliRun {
  int rc = -1;
  std::string out, err;
};

/// Runs `vdbloc ARGS` (shell syntax), capturing stdout and stderr (stderr via a file in `dir`).
inline CliRun runCli(const std::string& args, const std::filesystem::path& dir) {
  if (!std::filesystem::exists(cliPath())) {
    ADD_FAILURE() << "CLI not built at " << cliPath() << " (build vdbloc_cli or set VDBLOC_CLI)";
    return {};
  }
  const std::string errf = (dir / "stderr.txt").string();
  const std::string cmd = cliPath() + " " + args + " 2>" + errf;
  CliRun r;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return {-1, {}, "popen failed"};
  std::array<char, 4096> buf;
  std::size_t k;
  while ((k = std::fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), k);
  const int st = ::pclose(p);
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  std::ifstream e(errf);
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  return r;
}

}  // namespace vdbloc::test

/// Skips the test (with a clear message) when ../shared/data/<sub> is absent; fails in CI.
#define VDBLOC_REQUIRE_DATA(sub)                                                                  \
  do {                                                                                            \
    const auto _p = ::vdbloc::test::dataDir() / (sub);                                            \
    if (!std::filesystem::exists(_p)) {                                                           \
      if (::vdbloc::test::inCI()) FAIL() << "real data missing in CI: " << _p;                    \
      GTEST_SKIP() << "real data not found at " << _p << " (set VDBLOC_DATA_DIR); skipping";      \
    }                                                                                             \
  } while (0)

/// Skips when the Vulkan backend is not built or no Vulkan device (lavapipe counts) answers.
#define VDBLOC_REQUIRE_VULKAN()                                                                   \
  do {                                                                                            \
    const auto _s = ::vdbloc::vulkanStatus(true);                                                 \
    if (!_s.available) {                                                                          \
      if (::vdbloc::test::inCI() && _s.compiled) FAIL() << "Vulkan (lavapipe) expected in CI: " << _s.reason; \
      GTEST_SKIP() << "Vulkan unavailable: " << _s.reason;                                        \
    }                                                                                             \
  } while (0)
