# The counts of one controller step with 1 and 11 Adam iterations turned into instructions per
# iteration ((count(11) - count(1)) / 10) and per step at 100 iterations (count(1) + 99 per
# iteration), for instruction_counts.cmake (callgrind, x86) and qemu_instruction_counts.cmake
# (qemu, aarch64). The including script defines count(plant scalar iterations out).
function(pinnpid_per_iteration_counts plant scalar per_iteration_out per_step_out)
  count(${plant} ${scalar} 1 one)
  count(${plant} ${scalar} 11 eleven)
  math(EXPR per_iteration "(${eleven} - ${one}) / 10")
  math(EXPR per_step "${one} + 99 * ${per_iteration}")
  if(per_iteration LESS_EQUAL 0)
    message(FATAL_ERROR "no instructions counted per iteration for ${plant} ${scalar}")
  endif()
  set(${per_iteration_out} ${per_iteration} PARENT_SCOPE)
  set(${per_step_out} ${per_step} PARENT_SCOPE)
endfunction()
