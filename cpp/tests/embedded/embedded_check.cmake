# ctest script: cross-compiles cpp/tests/embedded/core_check.cpp for aarch64 (with the default
# flags, and with -ffp-contract=off), runs it under qemu-aarch64, and compares every number with
# the x86 build's (HOST_CHECK, HOST_CHECK_NO_CONTRACTION) within 1e-12 (relative to
# max(1, |value|)). Exits 77 (ctest: skipped) without the cross toolchain or qemu.
# -D: SOURCE_DIR, WORK_DIR, HOST_CHECK, HOST_CHECK_NO_CONTRACTION, EIGEN_INCLUDE_DIR
include(${CMAKE_CURRENT_LIST_DIR}/aarch64_build.cmake)
pinnpid_build_aarch64(core_check core_check_no_contraction)
# Each pair (default flags; -ffp-contract=off on both sides) runs on both machines and is
# compared: the default pair on the network, Jacobians and gradients (controller steps printed),
# the pair without contraction on everything, controller steps included.
function(run_and_compare target_name host_check mode)
  execute_process(COMMAND ${QEMU} -L /usr/aarch64-linux-gnu ${WORK_DIR}/${target_name} ${SOURCE_DIR}/models
                  RESULT_VARIABLE rc OUTPUT_VARIABLE target_out ERROR_VARIABLE target_err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${target_name} failed under qemu-aarch64 (exit ${rc}):\n${target_out}\n${target_err}")
  endif()
  execute_process(COMMAND ${host_check} ${SOURCE_DIR}/models RESULT_VARIABLE rc OUTPUT_VARIABLE host_out
                  ERROR_VARIABLE host_err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${host_check} failed on the host (exit ${rc}):\n${host_out}\n${host_err}")
  endif()
  # The comparison needs full double precision, which CMake's math lacks: the host check does it.
  file(WRITE ${WORK_DIR}/${target_name}.aarch64.txt "${target_out}")
  file(WRITE ${WORK_DIR}/${target_name}.x86.txt "${host_out}")
  execute_process(COMMAND ${host_check} --compare ${WORK_DIR}/${target_name}.x86.txt
                          ${WORK_DIR}/${target_name}.aarch64.txt 1e-12 ${mode}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE compare_out)
  message("${target_name} (${mode}): ${compare_out}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "aarch64 and x86 disagree (${target_name})")
  endif()
endfunction()
run_and_compare(core_check ${HOST_CHECK} network)
run_and_compare(core_check_no_contraction ${HOST_CHECK_NO_CONTRACTION} all)
