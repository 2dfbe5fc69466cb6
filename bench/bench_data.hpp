/// @file bench_data.hpp
/// @brief Where the benchmarks find the real data: $VDBLOC_DATA_DIR when set (the GPU machine gets a
/// packed subset that way), else the ../shared/data configured at build time.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <string>

namespace vdbloc::bench {

inline std::filesystem::path dataDir() {
  if (const char* e = std::getenv("VDBLOC_DATA_DIR"); e && *e) return e;
  return VDBLOC_BENCH_DATA_DIR;
}

/// dataDir() / rel, as a string.
inline std::string dataFile(const std::string& rel) { return (dataDir() / rel).string(); }

}  // namespace vdbloc::bench
