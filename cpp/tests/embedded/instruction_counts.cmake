# ctest script: instructions (callgrind Ir, deterministic) of one controller step with 1 and 11
# Adam iterations, per model and scalar type; per iteration = (Ir(11) - Ir(1)) / 10, per step
# at 100 iterations = Ir(1) + 99 per iteration. Prints the table and the implied times on a
# 400 MHz Cortex-M7 and a 1.5 GHz Cortex-A72 at an assumed 1 instruction per cycle (x86
# instruction counts stand in for ARM ones: an estimate). Exits 77 without valgrind.
# -D: TOOL, MODELS, WORK_DIR
find_program(VALGRIND valgrind)
if(NOT VALGRIND)
  message("SKIP: valgrind not found (Debian valgrind)")
  cmake_language(EXIT 77)
endif()
file(MAKE_DIRECTORY ${WORK_DIR})
function(count plant scalar iterations out)
  set(file ${WORK_DIR}/callgrind.${plant}.${scalar}.${iterations})
  execute_process(COMMAND ${VALGRIND} --tool=callgrind --collect-atstart=no --toggle-collect=pinnpid_measured_step*
                          --callgrind-out-file=${file} ${TOOL} ${MODELS} ${plant} ${scalar} ${iterations}
                  RESULT_VARIABLE rc OUTPUT_QUIET ERROR_QUIET)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "callgrind run failed: ${plant} ${scalar} ${iterations}")
  endif()
  file(STRINGS ${file} totals REGEX "^(summary|totals):")
  list(GET totals 0 line)
  string(REGEX MATCH "[0-9]+" ir "${line}")
  set(${out} ${ir} PARENT_SCOPE)
endfunction()
include(${CMAKE_CURRENT_LIST_DIR}/per_iteration_counts.cmake)
message("model        scalar  instr/iteration  instr/step(100 it)  est. Cortex-M7 400 MHz  est. Cortex-A72 1.5 GHz")
foreach(plant msd manipulator)
  foreach(scalar float double)
    pinnpid_per_iteration_counts(${plant} ${scalar} per_iteration per_step)
    math(EXPR m7_us "${per_step} / 400")
    math(EXPR a72_us "${per_step} * 2 / 3000")
    message("${plant}  ${scalar}  ${per_iteration}  ${per_step}  ${m7_us} us/step  ${a72_us} us/step")
  endforeach()
endforeach()
