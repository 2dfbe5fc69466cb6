# Finds vdbloc's dependencies (all from Debian packages, CUDA from /usr/local/cuda).
# Order matters: TBB's CONFIG package before OpenVDB's FindTBB module (see shared FINDINGS).
find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(TBB CONFIG REQUIRED)
list(APPEND CMAKE_MODULE_PATH /usr/lib/x86_64-linux-gnu/cmake/OpenVDB)
find_package(OpenVDB REQUIRED COMPONENTS openvdb nanovdb)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(ZLIB REQUIRED)
find_package(BZip2 REQUIRED)
find_package(PNG REQUIRED)
# PCL: only the libraries we use; PCLConfig's VTK/Qt targets are not needed for io/registration.
find_package(PCL 1.13 REQUIRED COMPONENTS common io kdtree search filters features registration)

add_library(vdbloc_deps_private INTERFACE)
target_include_directories(vdbloc_deps_private SYSTEM INTERFACE ${PCL_INCLUDE_DIRS} /usr/include)
target_compile_definitions(vdbloc_deps_private INTERFACE ${PCL_DEFINITIONS})
target_link_libraries(vdbloc_deps_private INTERFACE
  OpenVDB::openvdb TBB::tbb yaml-cpp nlohmann_json::nlohmann_json fmt::fmt spdlog::spdlog
  ZLIB::ZLIB BZip2::BZip2 PNG::PNG Threads::Threads
  pcl_common pcl_io pcl_kdtree pcl_search pcl_filters pcl_features pcl_registration)

# ---- CUDA -----------------------------------------------------------------------------------
set(VDBLOC_WITH_CUDA OFF)
if(NOT VDBLOC_CUDA STREQUAL "OFF")
  if(NOT CMAKE_CUDA_COMPILER AND EXISTS /usr/local/cuda/bin/nvcc)
    set(CMAKE_CUDA_COMPILER /usr/local/cuda/bin/nvcc)
  endif()
  include(CheckLanguage)
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
      set(CMAKE_CUDA_ARCHITECTURES 90)
    endif()
    set(CMAKE_CUDA_STANDARD 17)
    set(CMAKE_CUDA_STANDARD_REQUIRED ON)
    set(CMAKE_CUDA_HOST_COMPILER ${CMAKE_CXX_COMPILER})
    enable_language(CUDA)
    find_package(CUDAToolkit REQUIRED)
    set(VDBLOC_WITH_CUDA ON)
  elseif(VDBLOC_CUDA STREQUAL "ON")
    message(FATAL_ERROR "VDBLOC_CUDA=ON but no CUDA compiler was found (looked in /usr/local/cuda)")
  endif()
endif()

# ---- Vulkan ---------------------------------------------------------------------------------
set(VDBLOC_WITH_VULKAN OFF)
if(NOT VDBLOC_VULKAN STREQUAL "OFF")
  find_package(Vulkan COMPONENTS glslangValidator)
  find_program(VDBLOC_SPIRV_OPT spirv-opt)
  if(Vulkan_FOUND AND Vulkan_GLSLANG_VALIDATOR_EXECUTABLE)
    set(VDBLOC_WITH_VULKAN ON)
  elseif(VDBLOC_VULKAN STREQUAL "ON")
    message(FATAL_ERROR "VDBLOC_VULKAN=ON but the Vulkan loader or glslangValidator was not found "
                        "(apt-get install libvulkan-dev glslang-tools)")
  endif()
endif()
