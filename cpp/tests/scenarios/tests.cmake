# The scenario runner (pinnpid_scenarios) and its command-line front end.
pinnpid_add_gtest(pinnpid_scenario_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/scenario_runner_test.cpp
                  ${CMAKE_CURRENT_LIST_DIR}/plant_registration_test.cpp LIBS pinnpid_scenarios)
add_test(NAME PinnpidSim.HelpListsEveryScenario COMMAND pinnpid-sim --help)
set_property(GLOBAL APPEND PROPERTY PINNPID_BASELINE_ISA_TARGETS pinnpid-sim)
set_tests_properties(PinnpidSim.HelpListsEveryScenario PROPERTIES
  PASS_REGULAR_EXPRESSION "manipulator-regulation.*manipulator-servo.*msd-servo.*msd-servo-stable.*msd-frozen-disturbance.*msd-frozen-disturbance-stable")
# --realtime stops with the reason where it cannot do what it was asked (never a silent fallback).
add_test(NAME PinnpidSim.RealtimeRejectsAnUnknownCpu
         COMMAND pinnpid-sim --scenario msd-servo --controller fixed --realtime --cpu 1000)
set_tests_properties(PinnpidSim.RealtimeRejectsAnUnknownCpu PROPERTIES
  PASS_REGULAR_EXPRESSION "--realtime: cannot pin the thread to CPU 1000")
add_test(NAME PinnpidSim.RealtimeRejectsABadPriority
         COMMAND pinnpid-sim --scenario msd-servo --controller fixed --realtime --priority 100)
set_tests_properties(PinnpidSim.RealtimeRejectsABadPriority PROPERTIES
  PASS_REGULAR_EXPRESSION "--realtime: SCHED_FIFO priority 100 is outside 1\\.\\.99")
find_program(PINNPID_SETPRIV setpriv)
if(PINNPID_SETPRIV)
  # Without CAP_SYS_NICE (dropped from the bounding set, so even root lacks it after exec).
  add_test(NAME PinnpidSim.RealtimeSaysWhySchedFifoIsRefused
           COMMAND ${PINNPID_SETPRIV} --bounding-set -sys_nice $<TARGET_FILE:pinnpid-sim> --scenario msd-servo
                   --controller fixed --realtime --cpu 0)
  set_tests_properties(PinnpidSim.RealtimeSaysWhySchedFifoIsRefused PROPERTIES
    PASS_REGULAR_EXPRESSION "cannot set SCHED_FIFO priority 80: Operation not permitted \\(needs root or CAP_SYS_NICE")
endif()
add_test(NAME PinnpidSim.RejectsUnknownController COMMAND pinnpid-sim --scenario msd-servo --controller lqr)
set_tests_properties(PinnpidSim.RejectsUnknownController PROPERTIES
  PASS_REGULAR_EXPRESSION "unknown controller 'lqr'")

# The paper's results with the committed models (deterministic, about a minute in total).
pinnpid_add_gtest(pinnpid_paper_results_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/paper_results_test.cpp
                  ${CMAKE_CURRENT_LIST_DIR}/later_plants_results_test.cpp
                  LIBS pinnpid_scenarios)

pinnpid_add_gtest(pinnpid_fault_injection_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/fault_injection_test.cpp
                  ${CMAKE_CURRENT_LIST_DIR}/plant_change_test.cpp
                  LIBS pinnpid_scenarios)

# Budget compliance of every scenario on the real clock: labelled "timing" and run alone, like
# the controller's timing tests.
pinnpid_add_gtest(pinnpid_scenario_timing_tests TIMING SOURCES ${CMAKE_CURRENT_LIST_DIR}/scenario_budget_test.cpp
                  LIBS pinnpid_scenarios)
target_include_directories(pinnpid_scenario_timing_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/tests)

# Whether the issue's servo target is reachable at all (open-loop optimum on the exact model).
pinnpid_add_gtest(pinnpid_servo_feasibility_tests SOURCES ${CMAKE_CURRENT_LIST_DIR}/servo_feasibility_test.cpp
                  LIBS pinnpid_scenarios)

# Budget compliance with every core kept busy by stress-ng, in real-time mode (pinnpid-sim
# --realtime); the ordinary-process numbers are printed beside it. Skipped where stress-ng is
# missing or SCHED_FIFO is not permitted, with the reason.
if(PINNPID_BUILD_PYTHON)
  add_test(NAME LoadCompliance.RealtimeModeKeepsTheBudgetUnderLoad
           COMMAND ${Python_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/load_compliance.py --check
                   --sim $<TARGET_FILE:pinnpid-sim>)
  set_tests_properties(LoadCompliance.RealtimeModeKeepsTheBudgetUnderLoad PROPERTIES
    TIMEOUT 900 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE LABELS timing)
endif()

# The tuned fixed PID (controller "tuned") still has the grid's best gains (tools/tune_fixed_pid.py).
if(PINNPID_BUILD_PYTHON)
  add_test(NAME TunedFixedPid.CommittedGainsAreTheGridOptimum
           COMMAND ${Python_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/tune_fixed_pid.py --check)
  set_tests_properties(TunedFixedPid.CommittedGainsAreTheGridOptimum PROPERTIES
    ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python" TIMEOUT 900)
endif()
add_test(NAME PinnpidSim.RejectsGainsOfTheWrongLength
         COMMAND pinnpid-sim --scenario msd-servo --controller fixed --gains 1,2)
set_tests_properties(PinnpidSim.RejectsGainsOfTheWrongLength PROPERTIES
  PASS_REGULAR_EXPRESSION "--gains needs 3 values \\(2 given\\)")
add_test(NAME PinnpidSim.RejectsAnEstimatorOfFiveGains
         COMMAND pinnpid-sim --scenario msd-servo --controller adaptive --estimator 0.1,0,0.1,0.5,0.5)
set_tests_properties(PinnpidSim.RejectsAnEstimatorOfFiveGains PROPERTIES
  PASS_REGULAR_EXPRESSION "--estimator needs L,LD, L,LD,LW or L,LD,LW,LF, each in \\[0, 1\\]")
