# Reliability: corrupted weight files (every byte), and (with clang) the loader fuzzer.
pinnpid_add_gtest(pinnpid_reliability_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/byte_flip_test.cpp)

# libFuzzer on the loader for a bounded time (built with clang at test time; skipped without).
add_test(NAME WeightFileFuzzer.SixtySecondsWithoutFinding
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/fuzz -DSECONDS=60
                 -P ${CMAKE_CURRENT_LIST_DIR}/fuzz_test.cmake)
set_tests_properties(WeightFileFuzzer.SixtySecondsWithoutFinding PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77)
