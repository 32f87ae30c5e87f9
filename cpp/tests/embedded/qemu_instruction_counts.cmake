# ctest script: instructions executed on aarch64 by one controller step with 1 and 11 Adam
# iterations, per model and scalar type, counted exactly under qemu-aarch64 from its execution
# log (qemu_tb_count.awk; pinnpid_measured_step is built without sibling calls, so that its own
# instructions bracket the step). Per iteration = (count(11) - count(1)) / 10, per step at 100
# iterations = count(1) + 99 per iteration, as in instruction_counts.cmake (callgrind, x86). Prints
# the table with the implied time on a 1.5 GHz Cortex-A72 at an assumed 1 instruction per cycle
# (an estimate: the count is exact, the rate is not). Exits 77 without the cross toolchain or qemu.
# -D: SOURCE_DIR, WORK_DIR, EIGEN_INCLUDE_DIR
include(${CMAKE_CURRENT_LIST_DIR}/aarch64_build.cmake)
find_program(AWK awk)
if(NOT AWK)
  message("SKIP: needs awk")
  cmake_language(EXIT 77)
endif()
pinnpid_build_aarch64(step_instructions)
function(count plant scalar iterations out)
  execute_process(COMMAND ${QEMU} -L /usr/aarch64-linux-gnu -d in_asm,exec,nochain -D /dev/stdout
                          ${WORK_DIR}/step_instructions ${SOURCE_DIR}/models ${plant} ${scalar} ${iterations}
                  COMMAND ${AWK} -f ${SOURCE_DIR}/cpp/tests/embedded/qemu_tb_count.awk
                  RESULT_VARIABLE rc OUTPUT_VARIABLE counted ERROR_VARIABLE err)
  string(STRIP "${counted}" counted)
  if(NOT rc EQUAL 0 OR NOT counted MATCHES "^[0-9]+$" OR counted EQUAL 0)
    message(FATAL_ERROR "counting under qemu failed: ${plant} ${scalar} ${iterations}: '${counted}' ${err}")
  endif()
  set(${out} ${counted} PARENT_SCOPE)
endfunction()
message("aarch64 (qemu, exact counts; times estimated at 1 instruction per cycle)")
include(${CMAKE_CURRENT_LIST_DIR}/per_iteration_counts.cmake)
message("model        scalar  instr/iteration  instr/step(100 it)  est. Cortex-A72 1.5 GHz")
foreach(plant msd manipulator)
  foreach(scalar float double)
    pinnpid_per_iteration_counts(${plant} ${scalar} per_iteration per_step)
    math(EXPR a72_us "${per_step} * 2 / 3000")
    message("${plant}  ${scalar}  ${per_iteration}  ${per_step}  ${a72_us} us/step")
  endforeach()
endforeach()
