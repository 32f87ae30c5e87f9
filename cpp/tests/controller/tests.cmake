# Adaptive PID controller: gradient checks, optimiser against an independent solve, zero
# allocations, time budget, bad inputs.
set(_pinnpid_controller_tests ${CMAKE_CURRENT_LIST_DIR})

pinnpid_add_gtest(pinnpid_controller_tests SOURCES
  ${_pinnpid_controller_tests}/gradient_test.cpp)
target_include_directories(pinnpid_controller_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/tests)
