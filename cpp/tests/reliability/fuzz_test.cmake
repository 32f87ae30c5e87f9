# ctest script: builds the weight-file fuzzer with clang and runs it for SECONDS seconds on a
# seed corpus of valid files. Exits 77 (ctest: skipped) when clang with libFuzzer is missing.
# -D: SOURCE_DIR, WORK_DIR, SECONDS
include(${CMAKE_CURRENT_LIST_DIR}/clang_sanitizer.cmake)
pinnpid_require_clang(-fsanitize=fuzzer,address,undefined
  "#include <cstddef>\n#include <cstdint>\nextern \"C\" int LLVMFuzzerTestOneInput(const uint8_t*, size_t) { return 0; }\n")
pinnpid_build_with_clang(${SOURCE_DIR}/cpp/tests/reliability/fuzz "the fuzzer")
# Seed corpus: the committed models and fixtures, each in both modes (whole file; body only).
file(REMOVE_RECURSE ${WORK_DIR}/corpus)
file(MAKE_DIRECTORY ${WORK_DIR}/corpus)
file(GLOB seeds ${SOURCE_DIR}/models/*.pinn ${SOURCE_DIR}/cpp/tests/data/*.pinn)
set(index 0)
foreach(seed IN LISTS seeds)
  file(READ ${seed} content)
  string(FIND "${content}" "checksum fnv1a64 " at REVERSE)
  string(SUBSTRING "${content}" 0 ${at} body)
  file(WRITE ${WORK_DIR}/corpus/whole_${index} "0${content}")
  file(WRITE ${WORK_DIR}/corpus/body_${index} "1${body}")
  math(EXPR index "${index} + 1")
endforeach()
execute_process(COMMAND ${WORK_DIR}/build/weight_file_fuzzer -max_total_time=${SECONDS} -timeout=10 -rss_limit_mb=2048
                        -max_len=400000 -print_final_stats=1 ${WORK_DIR}/corpus
                WORKING_DIRECTORY ${WORK_DIR} RESULT_VARIABLE fuzzed)
if(NOT fuzzed EQUAL 0)
  message(FATAL_ERROR "the fuzzer found a failing input (exit ${fuzzed}); see the crash-* file in ${WORK_DIR}")
endif()
message("fuzzed ${SECONDS} s: no crash, no hang, every input loaded or rejected with a WeightFileError")
