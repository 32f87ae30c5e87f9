find_package(benchmark REQUIRED)
add_executable(pinnpid-bench bench_mlp.cpp)
target_link_libraries(pinnpid-bench PRIVATE pinnpid::pinnpid pinnpid_project_flags benchmark::benchmark)
set_target_properties(pinnpid-bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
