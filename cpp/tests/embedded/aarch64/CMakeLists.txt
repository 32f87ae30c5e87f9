# The core check cross-compiled for aarch64 Linux (configured by embedded_check.cmake with
# cmake/toolchains/aarch64-linux-gnu.cmake). Header-only core + Eigen's headers, nothing else.
cmake_minimum_required(VERSION 3.18)
project(pinnpid_aarch64_check LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_EXTENSIONS OFF)
add_executable(core_check ${PINNPID_SOURCE_DIR}/cpp/tests/embedded/core_check.cpp)
target_include_directories(core_check PRIVATE ${PINNPID_SOURCE_DIR}/cpp/include)
target_include_directories(core_check SYSTEM PRIVATE ${EIGEN_INCLUDE_DIR})
target_compile_definitions(core_check PRIVATE EIGEN_MAX_ALIGN_BYTES=32)
target_compile_options(core_check PRIVATE -O2 -Wall -Wextra -Werror)
target_link_options(core_check PRIVATE -static)
