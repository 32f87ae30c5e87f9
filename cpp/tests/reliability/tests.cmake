# Reliability: corrupted weight files (every byte), and (with clang) the loader fuzzer.
pinnpid_add_gtest(pinnpid_reliability_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/byte_flip_test.cpp)
