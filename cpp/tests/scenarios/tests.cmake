# The scenario runner (pinnpid_scenarios) and its command-line front end.
pinnpid_add_gtest(pinnpid_scenario_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/scenario_runner_test.cpp
                  LIBS pinnpid_scenarios)
add_test(NAME PinnpidSim.HelpListsEveryScenario COMMAND pinnpid-sim --help)
set_tests_properties(PinnpidSim.HelpListsEveryScenario PROPERTIES
  PASS_REGULAR_EXPRESSION "manipulator-regulation.*manipulator-servo.*msd-servo.*msd-servo-stable.*msd-frozen-disturbance.*msd-frozen-disturbance-stable")
add_test(NAME PinnpidSim.RejectsUnknownController COMMAND pinnpid-sim --scenario msd-servo --controller lqr)
set_tests_properties(PinnpidSim.RejectsUnknownController PROPERTIES
  PASS_REGULAR_EXPRESSION "unknown controller 'lqr'")

# The paper's results with the committed models (deterministic, about a minute in total).
pinnpid_add_gtest(pinnpid_paper_results_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/paper_results_test.cpp
                  LIBS pinnpid_scenarios)

pinnpid_add_gtest(pinnpid_fault_injection_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/fault_injection_test.cpp
                  LIBS pinnpid_scenarios)

# Budget compliance of every scenario on the real clock: labelled "timing" and run alone, like
# the controller's timing tests.
pinnpid_add_gtest(pinnpid_scenario_timing_tests TIMING SOURCES ${CMAKE_CURRENT_LIST_DIR}/scenario_budget_test.cpp
                  LIBS pinnpid_scenarios)
target_include_directories(pinnpid_scenario_timing_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/tests)

# Whether the issue's servo target is reachable at all (open-loop optimum on the exact model).
pinnpid_add_gtest(pinnpid_servo_feasibility_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/servo_feasibility_test.cpp
                  LIBS pinnpid_scenarios)
