// Build-tree paths for the tests (see tests/CMakeLists.txt).
#include "test_support.hpp"

namespace vdbloc::test {
const char* configuredDataDir() { return VDBLOC_TEST_DATA_DIR; }
const char* configuredBinaryDir() { return VDBLOC_BINARY_DIR; }
const char* configuredSourceDir() { return VDBLOC_SOURCE_DIR; }
}  // namespace vdbloc::test
