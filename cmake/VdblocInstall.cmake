# Installs the library and headers and exports a CMake package: find_package(vdbloc) -> vdbloc::vdbloc
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS vdbloc EXPORT vdblocTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/include/vdbloc DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/generated/include/vdbloc/config.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/vdbloc)
if(TARGET vdbloc_cli)
  install(TARGETS vdbloc_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(EXPORT vdblocTargets NAMESPACE vdbloc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vdbloc)
configure_package_config_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/vdblocConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/vdblocConfig.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vdbloc)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/vdblocConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/vdblocConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/vdblocConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/vdbloc)
