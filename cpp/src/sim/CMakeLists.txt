# pinnpid::plants: the CVODE ground-truth simulator (the plant models themselves are
# header-only in cpp/include/pinnpid/plants).
add_library(pinnpid_plants STATIC zoh_simulator.cpp)
add_library(pinnpid::plants ALIAS pinnpid_plants)
set_target_properties(pinnpid_plants PROPERTIES EXPORT_NAME plants POSITION_INDEPENDENT_CODE ON)
target_link_libraries(pinnpid_plants
  PUBLIC
    pinnpid::pinnpid
    SUNDIALS::cvode SUNDIALS::nvecserial SUNDIALS::sunmatrixdense SUNDIALS::sunlinsoldense
  PRIVATE
    $<BUILD_INTERFACE:pinnpid_project_flags>)
# EIGEN_MAX_ALIGN_BYTES comes with pinnpid::pinnpid (see the top-level CMakeLists.txt): this
# library hands Eigen::VectorXd / MatrixXd to callers that may be compiled with other ISA flags.
