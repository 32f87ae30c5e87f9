# ctest script: cross-compiles cpp/tests/embedded/core_check.cpp for aarch64, runs it under
# qemu-aarch64, and compares every number with the x86 build's (HOST_CHECK) within 1e-12
# (relative to max(1, |value|)). Exits 77 (ctest: skipped) without the cross toolchain or qemu.
# -D: SOURCE_DIR, WORK_DIR, HOST_CHECK, EIGEN_INCLUDE_DIR
find_program(CROSS_CXX aarch64-linux-gnu-g++)
find_program(QEMU qemu-aarch64)
if(NOT CROSS_CXX OR NOT QEMU)
  message("SKIP: needs aarch64-linux-gnu-g++ and qemu-aarch64 (Debian g++-aarch64-linux-gnu, qemu-user; tools/setup.sh installs them)")
  cmake_language(EXIT 77)
endif()
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR}/cpp/tests/embedded/aarch64 -B ${WORK_DIR} -G Ninja
                        -DCMAKE_TOOLCHAIN_FILE=${SOURCE_DIR}/cmake/toolchains/aarch64-linux-gnu.cmake
                        -DPINNPID_SOURCE_DIR=${SOURCE_DIR} -DEIGEN_INCLUDE_DIR=${EIGEN_INCLUDE_DIR}
                RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "configuring the aarch64 build failed:\n${log}")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR} RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the aarch64 build failed:\n${log}")
endif()
execute_process(COMMAND ${QEMU} -L /usr/aarch64-linux-gnu ${WORK_DIR}/core_check ${SOURCE_DIR}/models
                RESULT_VARIABLE rc OUTPUT_VARIABLE target_out ERROR_VARIABLE target_err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "core_check failed under qemu-aarch64 (exit ${rc}):\n${target_out}\n${target_err}")
endif()
execute_process(COMMAND ${HOST_CHECK} ${SOURCE_DIR}/models RESULT_VARIABLE rc OUTPUT_VARIABLE host_out ERROR_VARIABLE host_err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "core_check failed on the host (exit ${rc}):\n${host_out}\n${host_err}")
endif()
string(REPLACE "\n" ";" target_lines "${target_out}")
string(REPLACE "\n" ";" host_lines "${host_out}")
list(LENGTH target_lines count)
list(LENGTH host_lines host_count)
if(NOT count EQUAL host_count)
  message(FATAL_ERROR "aarch64 printed ${count} lines, x86 ${host_count}")
endif()
# Compare numerically in a helper language CMake has: write both to files and let the
# comparison run in CMake math would lose precision, so hand them to the host check itself.
file(WRITE ${WORK_DIR}/aarch64.txt "${target_out}")
file(WRITE ${WORK_DIR}/x86.txt "${host_out}")
execute_process(COMMAND ${HOST_CHECK} --compare ${WORK_DIR}/x86.txt ${WORK_DIR}/aarch64.txt 1e-12
                RESULT_VARIABLE rc OUTPUT_VARIABLE compare_out)
message("${compare_out}")
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "aarch64 and x86 disagree")
endif()
