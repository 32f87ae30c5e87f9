add_executable(pinnpid-demo pinnpid_demo.cpp)
target_link_libraries(pinnpid-demo PRIVATE pinnpid::plants pinnpid_project_flags)
set_target_properties(pinnpid-demo PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
