# The paper's closed-loop experiments: scenarios, the controllers and MPC baselines around the
# real-time core, the CVODE plant in the loop, metrics and reports.
add_library(pinnpid_scenarios STATIC scenario.cpp closed_loop.cpp report.cpp)
target_include_directories(pinnpid_scenarios PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(pinnpid_scenarios PUBLIC pinnpid::pinnpid pinnpid::plants PkgConfig::IPOPT
                      PRIVATE pinnpid_project_flags)
target_compile_definitions(pinnpid_scenarios PRIVATE PINNPID_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(pinnpid_scenarios PROPERTIES POSITION_INDEPENDENT_CODE ON)
