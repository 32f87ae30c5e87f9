# MLP core: evaluation and Jacobians, kernels, zero-allocation proof, weight files, torch
# fixtures, and headers generated at build time by pinnpid-weights-to-header.
set(_pinnpid_mlp_tests ${CMAKE_CURRENT_LIST_DIR})
set(_pinnpid_test_data ${PROJECT_SOURCE_DIR}/cpp/tests/data)

pinnpid_add_gtest(pinnpid_mlp_tests CI_SANITIZE SOURCES
  ${_pinnpid_mlp_tests}/mlp_evaluation_test.cpp
  ${_pinnpid_mlp_tests}/mlp_kernels_test.cpp
  ${_pinnpid_mlp_tests}/weight_file_test.cpp
  ${_pinnpid_mlp_tests}/torch_fixture_test.cpp
  ${_pinnpid_mlp_tests}/vector_jacobian_product_test.cpp)

# Its own binary: it replaces the global allocation functions and redefines eigen_assert.
pinnpid_add_gtest(pinnpid_mlp_allocation_tests CI_SANITIZE SOURCES ${_pinnpid_mlp_tests}/mlp_allocation_test.cpp)
target_include_directories(pinnpid_mlp_allocation_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/tests)

# Generated headers: <fixture>.pinn -> generated_models/<name>.hpp.
set(_pinnpid_generated_models ${CMAKE_CURRENT_BINARY_DIR}/generated_models)
set(_pinnpid_generated_headers "")
foreach(_model IN ITEMS "manipulator_7x64x4x4;manipulator_double;double"
                        "manipulator_7x64x4x4;manipulator_float;float"
                        "msd_4x32x3x2;msd_double;double"
                        "msd_4x32x3x2;msd_float;float")
  list(GET _model 0 _fixture)
  list(GET _model 1 _name)
  list(GET _model 2 _scalar)
  set(_header ${_pinnpid_generated_models}/${_name}.hpp)
  add_custom_command(
    OUTPUT ${_header}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_pinnpid_generated_models}
    COMMAND pinnpid-weights-to-header ${_pinnpid_test_data}/${_fixture}.pinn ${_header} --name ${_name} --scalar ${_scalar}
    DEPENDS pinnpid-weights-to-header ${_pinnpid_test_data}/${_fixture}.pinn
    COMMENT "Generating ${_name}.hpp from ${_fixture}.pinn"
    VERBATIM)
  list(APPEND _pinnpid_generated_headers ${_header})
endforeach()

pinnpid_add_gtest(pinnpid_mlp_generated_header_tests SOURCES
  ${_pinnpid_mlp_tests}/generated_header_test.cpp ${_pinnpid_generated_headers})
target_include_directories(pinnpid_mlp_generated_header_tests PRIVATE ${_pinnpid_generated_models})

# The firmware configuration: no exceptions, no RTTI, no file I/O.
add_executable(pinnpid_mlp_no_exceptions ${_pinnpid_mlp_tests}/generated_header_no_exceptions.cpp
               ${_pinnpid_generated_models}/manipulator_float.hpp)
target_include_directories(pinnpid_mlp_no_exceptions PRIVATE ${_pinnpid_generated_models})
target_link_libraries(pinnpid_mlp_no_exceptions PRIVATE pinnpid::pinnpid pinnpid_project_flags)
target_compile_options(pinnpid_mlp_no_exceptions PRIVATE -fno-exceptions -fno-rtti)
target_compile_definitions(pinnpid_mlp_no_exceptions PRIVATE PINNPID_NO_FILE_IO)
add_test(NAME MlpNoExceptions.GeneratedFloatHeaderPassesTestVector COMMAND pinnpid_mlp_no_exceptions)
set_property(GLOBAL APPEND PROPERTY PINNPID_BASELINE_ISA_TARGETS pinnpid_mlp_no_exceptions pinnpid-weights-to-header)

# The committed fixtures are what the Python generator produces (needs the project's venv).
set(_pinnpid_venv_python ${PROJECT_SOURCE_DIR}/.venv/bin/python)
if(EXISTS ${_pinnpid_venv_python})
  add_test(NAME MlpFixtures.ReproducedByTorchGenerator
           COMMAND ${_pinnpid_venv_python} ${PROJECT_SOURCE_DIR}/tools/make_test_models.py --check
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(MlpFixtures.ReproducedByTorchGenerator PROPERTIES TIMEOUT 300)
endif()

# The generator refuses what it cannot turn into a verified header, with a clear message.
add_test(NAME MlpWeightsToHeader.RejectsMissingInput
         COMMAND pinnpid-weights-to-header ${CMAKE_CURRENT_BINARY_DIR}/no_such_model.pinn
                 ${CMAKE_CURRENT_BINARY_DIR}/unused.hpp --name unused)
set_tests_properties(MlpWeightsToHeader.RejectsMissingInput PROPERTIES
  PASS_REGULAR_EXPRESSION "cannot open: cannot open weight file '.*no_such_model.pinn'")
add_test(NAME MlpWeightsToHeader.RejectsBadIdentifier
         COMMAND pinnpid-weights-to-header ${_pinnpid_test_data}/msd_4x32x3x2.pinn
                 ${CMAKE_CURRENT_BINARY_DIR}/unused.hpp --name 2fast)
set_tests_properties(MlpWeightsToHeader.RejectsBadIdentifier PROPERTIES
  PASS_REGULAR_EXPRESSION "--name must be a C\\+\\+ identifier, got '2fast'")
