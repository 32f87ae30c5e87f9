# ctest script: builds concurrency_check with clang's ThreadSanitizer and runs it; a data race is
# a failure. Exits 77 (ctest: skipped) when clang or its TSan runtime is missing.
# -D: SOURCE_DIR, WORK_DIR, MODEL, STEPS
include(${CMAKE_CURRENT_LIST_DIR}/clang_sanitizer.cmake)
pinnpid_require_clang(-fsanitize=thread "int main() { return 0; }\n")
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR}/cpp/tests/reliability/concurrency -B ${WORK_DIR}/build
                        -G Ninja -DCMAKE_CXX_COMPILER=${CLANGXX} -DCMAKE_BUILD_TYPE=RelWithDebInfo
                        -DPINNPID_INCLUDE_DIR=${SOURCE_DIR}/cpp/include -DPINNPID_TEST_DIR=${SOURCE_DIR}/cpp/tests
                RESULT_VARIABLE configured OUTPUT_QUIET)
if(NOT configured EQUAL 0)
  message(FATAL_ERROR "configuring the ThreadSanitizer build failed")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/build RESULT_VARIABLE built OUTPUT_VARIABLE log ERROR_VARIABLE log)
if(NOT built EQUAL 0)
  message(FATAL_ERROR "building the ThreadSanitizer check failed:\n${log}")
endif()
set(ENV{TSAN_OPTIONS} "halt_on_error=1:abort_on_error=1")
execute_process(COMMAND ${WORK_DIR}/build/concurrency_check ${MODEL} ${STEPS} RESULT_VARIABLE ran)
if(NOT ran EQUAL 0)
  message(FATAL_ERROR "concurrency_check under ThreadSanitizer failed (exit ${ran})")
endif()
