cmake_minimum_required(VERSION 3.24)
# C is enabled because PCL's VTK dependency calls find_package(MPI COMPONENTS C).
project(vdbloc VERSION 0.1.0 LANGUAGES C CXX DESCRIPTION "GPU-accelerated LiDAR map-based localization")

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(VDBLOC_CUDA AUTO CACHE STRING "Build the CUDA backend: AUTO|ON|OFF")
set(VDBLOC_VULKAN AUTO CACHE STRING "Build the Vulkan compute backend: AUTO|ON|OFF")
set_property(CACHE VDBLOC_CUDA PROPERTY STRINGS AUTO ON OFF)
set_property(CACHE VDBLOC_VULKAN PROPERTY STRINGS AUTO ON OFF)
set(VDBLOC_SANITIZE "" CACHE STRING "Sanitizers for host code, e.g. address,undefined")
option(VDBLOC_BUILD_TESTS "Build the test suite" ON)
option(VDBLOC_BUILD_BENCH "Build the benchmarks" ON)
option(VDBLOC_BUILD_TOOLS "Build the vdbloc command-line program" ON)
set(VDBLOC_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/data" CACHE PATH
    "Real recorded data used by tests and benchmarks (tests skip when it is absent)")

get_filename_component(VDBLOC_DATA_DIR "${VDBLOC_DATA_DIR}" REALPATH)

# ccache, when installed, shares object files between build trees (and CI re-runs).
find_program(VDBLOC_CCACHE ccache)
if(VDBLOC_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_C_COMPILER_LAUNCHER ${VDBLOC_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${VDBLOC_CCACHE})
  set(CMAKE_CUDA_COMPILER_LAUNCHER ${VDBLOC_CCACHE})
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(VdblocDependencies)
include(VdblocCompilerOptions)

# ---------------------------------------------------------------------------------------------
# The library: every host/**/*.cpp; CUDA and Vulkan parts only when enabled.
file(GLOB_RECURSE VDBLOC_HOST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/host/*.cpp)
list(FILTER VDBLOC_HOST_SOURCES EXCLUDE REGEX "/host/vulkan/")
file(GLOB_RECURSE VDBLOC_VULKAN_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/host/vulkan/*.cpp)
file(GLOB_RECURSE VDBLOC_CUDA_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/kernels/*.cu)
file(GLOB_RECURSE VDBLOC_SHADERS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/shaders/*.comp)

add_library(vdbloc SHARED ${VDBLOC_HOST_SOURCES})
add_library(vdbloc::vdbloc ALIAS vdbloc)
# Backend availability lives in a generated header, not on the command line, so that objects that
# do not look at it are identical between CUDA/Vulkan and CPU-only builds (ccache hits).
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/config.hpp.in
               ${CMAKE_CURRENT_BINARY_DIR}/generated/include/vdbloc/config.hpp @ONLY)
target_include_directories(vdbloc
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
         $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/generated/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/host ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(vdbloc
  PUBLIC Eigen3::Eigen
  PRIVATE vdbloc_deps_private)
vdbloc_set_warnings(vdbloc)
set_target_properties(vdbloc PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  EXPORT_NAME vdbloc)

if(VDBLOC_WITH_VULKAN)
  include(VdblocShaders)
  vdbloc_embed_shaders(vdbloc ${VDBLOC_SHADERS})
  target_sources(vdbloc PRIVATE ${VDBLOC_VULKAN_SOURCES})
  target_link_libraries(vdbloc PRIVATE Vulkan::Vulkan)
endif()
if(VDBLOC_WITH_CUDA)
  add_library(vdbloc_cuda STATIC ${VDBLOC_CUDA_SOURCES})
  target_include_directories(vdbloc_cuda PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include
                             ${CMAKE_CURRENT_BINARY_DIR}/generated/include
                             ${CMAKE_CURRENT_SOURCE_DIR}/host /usr/include /usr/include/eigen3)
  # -lineinfo: source lines for Nsight Compute's source view (no effect on the generated code)
  target_compile_options(vdbloc_cuda PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:--expt-relaxed-constexpr -lineinfo
    -diag-suppress=20012,20011,20013,20014,20015 -Xcompiler=-fPIC,-Wall,-Wno-unknown-pragmas>)  # Eigen's nvcc pragmas in the host pass
  set_target_properties(vdbloc_cuda PROPERTIES POSITION_INDEPENDENT_CODE ON CUDA_SEPARABLE_COMPILATION OFF)
  target_link_libraries(vdbloc_cuda PRIVATE CUDA::cudart_static)
  # LINK_ONLY: the host objects get no CUDA include flags, so they are identical to a CPU-only build's
  target_link_libraries(vdbloc PRIVATE $<LINK_ONLY:vdbloc_cuda> $<LINK_ONLY:CUDA::cudart_static>)
endif()

# ---------------------------------------------------------------------------------------------
if(VDBLOC_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(VDBLOC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(VDBLOC_BUILD_BENCH)
  add_subdirectory(bench)
endif()

include(VdblocInstall)

message(STATUS "vdbloc: CUDA backend ${VDBLOC_WITH_CUDA}, Vulkan backend ${VDBLOC_WITH_VULKAN}, "
               "sanitize '${VDBLOC_SANITIZE}', data ${VDBLOC_DATA_DIR}")
