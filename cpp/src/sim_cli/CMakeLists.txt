add_executable(pinnpid-sim pinnpid_sim.cpp)
target_link_libraries(pinnpid-sim PRIVATE pinnpid_scenarios pinnpid_project_flags)
set_target_properties(pinnpid-sim PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
