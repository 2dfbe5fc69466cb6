/// @file bench_data.hpp
/// @brief Where the benchmarks find the real data: the tests' rule (tests/data_dir.hpp) with the
/// ../shared/data configured at build time.
#pragma once

#include <filesystem>
#include <string>

#include "../tests/data_dir.hpp"

namespace vdbloc::bench {

inline std::filesystem::path dataDir() { return test::dataDirOr(VDBLOC_BENCH_DATA_DIR); }

/// dataDir() / rel, as a string.
inline std::string dataFile(const std::string& rel) { return (dataDir() / rel).string(); }

}  // namespace vdbloc::bench
