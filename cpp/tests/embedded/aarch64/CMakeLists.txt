# The core check cross-compiled for aarch64 Linux (configured by embedded_check.cmake with
# cmake/toolchains/aarch64-linux-gnu.cmake). Header-only core + Eigen's headers, nothing else.
cmake_minimum_required(VERSION 3.18)
project(pinnpid_aarch64_check LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_EXTENSIONS OFF)
foreach(check core_check core_check_no_contraction)
  add_executable(${check} ${PINNPID_SOURCE_DIR}/cpp/tests/embedded/core_check.cpp)
  target_include_directories(${check} PRIVATE ${PINNPID_SOURCE_DIR}/cpp/include)
  target_include_directories(${check} SYSTEM PRIVATE ${EIGEN_INCLUDE_DIR})
  target_compile_definitions(${check} PRIVATE EIGEN_MAX_ALIGN_BYTES=32)
  target_compile_options(${check} PRIVATE -O2 -Wall -Wextra -Werror)
  target_link_options(${check} PRIVATE -static)
endforeach()
target_compile_options(core_check_no_contraction PRIVATE -ffp-contract=off)

# One controller step for instruction counting under qemu (qemu_instruction_counts.cmake):
# -O3 for a Cortex-A72 as a release build would be, and no sibling calls, so that the counted
# function's own instructions bracket the whole step in qemu's execution trace.
add_executable(step_instructions ${PINNPID_SOURCE_DIR}/cpp/tests/embedded/step_instructions.cpp)
target_include_directories(step_instructions PRIVATE ${PINNPID_SOURCE_DIR}/cpp/include)
target_include_directories(step_instructions SYSTEM PRIVATE ${EIGEN_INCLUDE_DIR})
target_compile_definitions(step_instructions PRIVATE EIGEN_MAX_ALIGN_BYTES=32)
target_compile_options(step_instructions PRIVATE -O3 -mcpu=cortex-a72 -fno-optimize-sibling-calls -Wall -Wextra -Werror)
target_link_options(step_instructions PRIVATE -static)
