/// @file data_dir.hpp
/// @brief The real-data rule of the tests and the benchmarks (no gtest here, so bench/ includes it
/// too): $VDBLOC_DATA_DIR when set and not empty (the GPU machine gets a packed subset that way),
/// else the ../shared/data configured at build time.
#pragma once

#include <cstdlib>
#include <filesystem>

namespace vdbloc::test {

inline std::filesystem::path dataDirOr(const char* configured) {
  if (const char* e = std::getenv("VDBLOC_DATA_DIR"); e && *e) return e;
  return configured;
}

}  // namespace vdbloc::test
