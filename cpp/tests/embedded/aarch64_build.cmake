# Included by the aarch64 ctest scripts: skips (exit 77) without the cross toolchain or qemu,
# then configures the aarch64 project (cpp/tests/embedded/aarch64) in WORK_DIR and builds the
# given targets with it. Needs SOURCE_DIR, WORK_DIR, EIGEN_INCLUDE_DIR.
find_program(CROSS_CXX aarch64-linux-gnu-g++)
find_program(QEMU qemu-aarch64)
if(NOT CROSS_CXX OR NOT QEMU)
  message("SKIP: needs aarch64-linux-gnu-g++ and qemu-aarch64 (Debian g++-aarch64-linux-gnu, qemu-user; tools/setup.sh installs them)")
  cmake_language(EXIT 77)
endif()

function(pinnpid_build_aarch64)
  execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR}/cpp/tests/embedded/aarch64 -B ${WORK_DIR} -G Ninja
                          -DCMAKE_TOOLCHAIN_FILE=${SOURCE_DIR}/cmake/toolchains/aarch64-linux-gnu.cmake
                          -DPINNPID_SOURCE_DIR=${SOURCE_DIR} -DEIGEN_INCLUDE_DIR=${EIGEN_INCLUDE_DIR}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "configuring the aarch64 build failed:\n${log}")
  endif()
  execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR} --target ${ARGN}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "the aarch64 build failed:\n${log}")
  endif()
endfunction()
