# ctest script: builds concurrency_check with clang's ThreadSanitizer and runs it; a data race is
# a failure. Exits 77 (ctest: skipped) when clang or its TSan runtime is missing.
# -D: SOURCE_DIR, WORK_DIR, MODEL, STEPS
include(${CMAKE_CURRENT_LIST_DIR}/clang_sanitizer.cmake)
pinnpid_require_clang(-fsanitize=thread "int main() { return 0; }\n")
pinnpid_build_with_clang(${SOURCE_DIR}/cpp/tests/reliability/concurrency "the ThreadSanitizer check")
set(ENV{TSAN_OPTIONS} "halt_on_error=1:abort_on_error=1")
execute_process(COMMAND ${WORK_DIR}/build/concurrency_check ${MODEL} ${STEPS} RESULT_VARIABLE ran)
if(NOT ran EQUAL 0)
  message(FATAL_ERROR "concurrency_check under ThreadSanitizer failed (exit ${ran})")
endif()
