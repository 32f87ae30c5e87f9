# The pinnpid Python module. pybind11 must come from pip (>= 2.12): Debian's 2.10 segfaults when
# a numpy 2 array meets a fixed-size Eigen argument. tools/setup.sh passes pybind11_DIR and
# Python_EXECUTABLE for the project's .venv.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.12 REQUIRED CONFIG)
message(STATUS "pinnpid: pybind11 ${pybind11_VERSION} for ${Python_EXECUTABLE}")

pybind11_add_module(pinnpid_python pinnpid_module.cpp controller_bindings.cpp)
set_target_properties(pinnpid_python PROPERTIES
  OUTPUT_NAME pinnpid
  LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/python)
target_link_libraries(pinnpid_python PRIVATE pinnpid::plants pinnpid_scenarios pinnpid_project_flags)
set(PINNPID_PYTHON_MODULE_DIR ${PROJECT_BINARY_DIR}/python CACHE INTERNAL "")
