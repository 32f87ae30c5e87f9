cmake_minimum_required(VERSION 3.18)
project(pinnpid VERSION 0.1.0 DESCRIPTION "PINN-based adaptive PID control" LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(PINNPID_BUILD_PLANTS "Build the CVODE plant library (needs SUNDIALS)" ON)
option(PINNPID_BUILD_TESTS "Build the GoogleTest suite and register pytest" ON)
option(PINNPID_BUILD_BENCH "Build the Google Benchmark executables" ON)
option(PINNPID_BUILD_PYTHON "Build the pybind11 module" ON)
option(PINNPID_BUILD_BASELINES "Build the Ipopt optimal-control baselines and their tests (needs Ipopt)" ON)
option(PINNPID_NESTED_SUITES "Register the tests that build the project again in nested trees (baseline ISA, sanitizers)" ON)
set(PINNPID_ARCH_FLAGS "auto" CACHE STRING
    "Target-ISA flags for the project's own binaries ('auto' = -march=x86-64-v3 on x86-64 CPUs with AVX2+FMA, none elsewhere)")
set(PINNPID_SHARED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared" CACHE PATH
    "Folder holding peer-data/ (optional; tests that need it skip when it is absent)")

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(PinnpidCompilerFlags)

find_package(Eigen3 3.4 REQUIRED CONFIG)

# ---------------------------------------------------------------------------
# pinnpid::pinnpid: the header-only real-time core (Eigen only).
add_library(pinnpid INTERFACE)
add_library(pinnpid::pinnpid ALIAS pinnpid)
target_include_directories(pinnpid INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(pinnpid INTERFACE Eigen3::Eigen)
# One Eigen heap ABI for every binary that uses pinnpid, whatever its -march: built with AVX
# Eigen aligns heap blocks to 32 bytes and frees them accordingly, built without it assumes
# malloc's 16 and calls plain free(). pinnpid::plants returns Eigen::VectorXd / MatrixXd across
# the library boundary, so a consumer with other ISA flags would corrupt the heap. Pinning the
# bound makes the alignment the same everywhere (it costs padding only).
target_compile_definitions(pinnpid INTERFACE EIGEN_MAX_ALIGN_BYTES=32)
target_compile_features(pinnpid INTERFACE cxx_std_17)

if(PINNPID_BUILD_PLANTS)
  find_package(SUNDIALS REQUIRED CONFIG COMPONENTS cvode nvecserial sunmatrixdense sunlinsoldense)
  message(STATUS "pinnpid: SUNDIALS ${SUNDIALS_VERSION}")
endif()

if(PINNPID_BUILD_BASELINES)
  # Ipopt ships no CMake package; its pkg-config file works for 3.11 (Debian 12) and 3.14 (13).
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
  message(STATUS "pinnpid: Ipopt ${IPOPT_VERSION}")
endif()

add_subdirectory(cpp/src)

if(PINNPID_BUILD_TESTS)
  enable_testing()
  add_subdirectory(cpp/tests)
endif()
if(PINNPID_BUILD_BENCH)
  add_subdirectory(cpp/bench)
endif()

# ---------------------------------------------------------------------------
# Installable package: find_package(pinnpid) gives pinnpid::pinnpid and pinnpid::plants.
install(DIRECTORY cpp/include/pinnpid DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
set(PINNPID_INSTALL_TARGETS pinnpid)
if(PINNPID_BUILD_PLANTS)
  list(APPEND PINNPID_INSTALL_TARGETS pinnpid_plants)
endif()
install(TARGETS ${PINNPID_INSTALL_TARGETS} EXPORT pinnpidTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
set(PINNPID_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/pinnpid)
install(EXPORT pinnpidTargets NAMESPACE pinnpid:: DESTINATION ${PINNPID_CMAKE_DIR})
configure_package_config_file(cmake/pinnpidConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/pinnpidConfig.cmake
  INSTALL_DESTINATION ${PINNPID_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/pinnpidConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/pinnpidConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/pinnpidConfigVersion.cmake
        DESTINATION ${PINNPID_CMAKE_DIR})
