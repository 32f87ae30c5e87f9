# Plant models and the CVODE simulator (pinnpid::plants).
set(_pinnpid_plant_tests
  plant_models_test
  msd_simulation_test
  manipulator_simulation_test
  nkfb22_data_test
  simulator_errors_test
  dc_motor_test
  two_tank_test)
foreach(_test IN LISTS _pinnpid_plant_tests)
  pinnpid_add_gtest(pinnpid_${_test}
    SOURCES ${CMAKE_CURRENT_LIST_DIR}/${_test}.cpp
    LIBS pinnpid::plants)
  # tests/support/ (the npz reader) is included as "support/...".
  target_include_directories(pinnpid_${_test} PRIVATE ${CMAKE_CURRENT_LIST_DIR}/..)
endforeach()
