# vdbloc_tests: everything that runs on the CPU and on lavapipe (CI). Label: cpu (and vulkan where
# a test name contains "Vulkan"). vdbloc_gpu_tests (label cuda): CUDA tests, run on the GPU machine.
find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB VDBLOC_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(vdbloc_tests ${VDBLOC_TEST_SOURCES})
target_include_directories(vdbloc_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/host)
target_link_libraries(vdbloc_tests PRIVATE vdbloc vdbloc_deps_private GTest::gtest GTest::gtest_main GTest::gmock)
# Build-tree paths go into test_paths.cpp only, so that the other test objects are identical
# across build trees (ccache hits).
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/test_paths.cpp PROPERTIES COMPILE_DEFINITIONS
  "VDBLOC_TEST_DATA_DIR=\"${VDBLOC_DATA_DIR}\";VDBLOC_SOURCE_DIR=\"${PROJECT_SOURCE_DIR}\";VDBLOC_BINARY_DIR=\"${PROJECT_BINARY_DIR}\"")
vdbloc_set_warnings(vdbloc_tests)
gtest_discover_tests(vdbloc_tests DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60
  PROPERTIES LABELS cpu ENVIRONMENT "VDBLOC_CLI=$<TARGET_FILE:vdbloc_cli>")

if(VDBLOC_WITH_CUDA)
  file(GLOB VDBLOC_GPU_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/gpu/test_*.cpp)
  if(VDBLOC_GPU_TEST_SOURCES)
    add_executable(vdbloc_gpu_tests ${VDBLOC_GPU_TEST_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/test_paths.cpp)
    target_include_directories(vdbloc_gpu_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/host)
    target_link_libraries(vdbloc_gpu_tests PRIVATE vdbloc vdbloc_deps_private GTest::gtest GTest::gtest_main)
    gtest_discover_tests(vdbloc_gpu_tests DISCOVERY_MODE PRE_TEST PROPERTIES LABELS cuda)
  endif()
endif()

# The exported package works for a consumer project (configure + build against the install tree).
add_test(NAME package_consumer
  COMMAND ${CMAKE_COMMAND} -DVDBLOC_BINARY_DIR=${PROJECT_BINARY_DIR}
          -DCONSUMER_SOURCE=${CMAKE_CURRENT_SOURCE_DIR}/consumer
          -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_work
          "-DVDBLOC_SANITIZE=${VDBLOC_SANITIZE}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
set_tests_properties(package_consumer PROPERTIES LABELS "cpu;package" TIMEOUT 300)
