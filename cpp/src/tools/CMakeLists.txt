# pinnpid-weights-to-header: weight file -> C++ header with the model as constants (for targets
# without a file system). Used at build time by the tests (cpp/tests/mlp/tests.cmake).
add_executable(pinnpid-weights-to-header weights_to_header.cpp)
target_link_libraries(pinnpid-weights-to-header PRIVATE pinnpid::pinnpid pinnpid_project_flags)
install(TARGETS pinnpid-weights-to-header RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
set_target_properties(pinnpid-weights-to-header PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
