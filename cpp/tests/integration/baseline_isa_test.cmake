# ctest script: configure and build the C++ suite with PINNPID_ARCH_FLAGS empty (baseline
# x86-64: SSE2, no AVX, no FMA contraction) in a build tree of its own, and run it there. The
# main build uses -march=x86-64-v3, so without this the code paths and rounding of a
# baseline build, the one a user who sets no flags or ships a generic binary gets, go untested.
# Left out there, as in tools/test.sh --sanitize: the timing tests (their bounds are for the
# main build), pytest and the torch checks (no Python module), and the tests that build their own
# binaries (consumer, fuzzer, embedded).
foreach(var SOURCE_DIR WORK_DIR GENERATOR SHARED_DIR BASELINES JOBS)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "baseline_isa_test.cmake: -D${var}= missing")
  endif()
endforeach()
function(run step)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "baseline-ISA suite: ${step} failed (${rc})")
  endif()
endfunction()
if(NOT EXISTS "${WORK_DIR}/CMakeCache.txt")
  run(configure ${CMAKE_COMMAND} -S "${SOURCE_DIR}" -B "${WORK_DIR}" -G "${GENERATOR}" -DCMAKE_BUILD_TYPE=Release
      "-DPINNPID_ARCH_FLAGS=" -DPINNPID_BUILD_PYTHON=OFF -DPINNPID_BUILD_BENCH=OFF
      -DPINNPID_BUILD_BASELINES=${BASELINES} "-DPINNPID_SHARED_DIR=${SHARED_DIR}")
endif()
run(build ${CMAKE_COMMAND} --build "${WORK_DIR}" -j ${JOBS})
run(ctest ${CMAKE_CTEST_COMMAND} --test-dir "${WORK_DIR}" --output-on-failure -j ${JOBS} -LE timing
    -E "consumer_project|WeightFileFuzzer|ThreadSanitizer|Embedded\\.|MlpFixtures|pytest")
