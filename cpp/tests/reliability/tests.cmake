# Reliability: corrupted weight files (every byte), and (with clang) the loader fuzzer.
pinnpid_add_gtest(pinnpid_reliability_tests CI_SANITIZE SOURCES ${CMAKE_CURRENT_LIST_DIR}/byte_flip_test.cpp)

# libFuzzer on the loader for a bounded time (built with clang at test time; skipped without).
add_test(NAME WeightFileFuzzer.SixtySecondsWithoutFinding
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/fuzz -DSECONDS=60
                 -P ${CMAKE_CURRENT_LIST_DIR}/fuzz_test.cmake)
set_tests_properties(WeightFileFuzzer.SixtySecondsWithoutFinding PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77)

# Two controllers in two threads against the same two stepped one after the other; and the
# same program under ThreadSanitizer (built with clang at test time; skipped without).
find_package(Threads REQUIRED)
add_executable(pinnpid_concurrency_check ${CMAKE_CURRENT_LIST_DIR}/concurrency/concurrency_check.cpp)
target_include_directories(pinnpid_concurrency_check PRIVATE ${PROJECT_SOURCE_DIR}/cpp/tests)
target_link_libraries(pinnpid_concurrency_check PRIVATE pinnpid::pinnpid pinnpid_project_flags Threads::Threads)
set_property(GLOBAL APPEND PROPERTY PINNPID_BASELINE_ISA_TARGETS pinnpid_concurrency_check)
add_test(NAME Concurrency.TwoThreadsMatchSequential
         COMMAND pinnpid_concurrency_check ${PROJECT_SOURCE_DIR}/models/manipulator.pinn 200)
add_test(NAME Concurrency.TwoThreadsUnderThreadSanitizer
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/tsan
                 -DMODEL=${PROJECT_SOURCE_DIR}/models/manipulator.pinn -DSTEPS=20
                 -P ${CMAKE_CURRENT_LIST_DIR}/concurrency_tsan.cmake)
set_tests_properties(Concurrency.TwoThreadsUnderThreadSanitizer PROPERTIES TIMEOUT 900 SKIP_RETURN_CODE 77)

# Soak with injected measurement faults (soak.cpp says what it checks). The short form here;
# the long form is `build/pinnpid_soak models/manipulator.pinn 1000000` (README, Reliability).
add_executable(pinnpid_soak ${CMAKE_CURRENT_LIST_DIR}/soak.cpp)
target_include_directories(pinnpid_soak PRIVATE ${PROJECT_SOURCE_DIR}/cpp/tests)
target_link_libraries(pinnpid_soak PRIVATE pinnpid::pinnpid pinnpid_project_flags)
set_property(GLOBAL APPEND PROPERTY PINNPID_BASELINE_ISA_TARGETS pinnpid_soak)
add_test(NAME Soak.TwentyThousandStepsWithFaults
         COMMAND pinnpid_soak ${PROJECT_SOURCE_DIR}/models/manipulator.pinn 20000 7)
set_tests_properties(Soak.TwentyThousandStepsWithFaults PROPERTIES TIMEOUT 600)
