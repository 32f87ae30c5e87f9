# Tests that exercise the project from the outside: the installed CMake package and pytest.
if(PINNPID_BUILD_PLANTS)
  add_test(NAME consumer_project_links_installed_package
    COMMAND ${CMAKE_COMMAND}
      -DBUILD_DIR=${PROJECT_BINARY_DIR}
      -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
      -DWORK_DIR=${PROJECT_BINARY_DIR}/consumer-test
      -DMODEL=${PROJECT_SOURCE_DIR}/cpp/tests/data/msd_4x32x3x2.pinn
      -DGENERATOR=${CMAKE_GENERATOR}
      -P ${CMAKE_CURRENT_LIST_DIR}/consumer_test.cmake)
  set_tests_properties(consumer_project_links_installed_package PROPERTIES TIMEOUT 600)
endif()

if(PINNPID_BUILD_PYTHON AND PINNPID_BUILD_PLANTS)
  # pytest runs with the module from this build dir first on its path, whatever .pth says.
  add_test(NAME pytest
    COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${PROJECT_SOURCE_DIR}/python/tests)
  set_tests_properties(pytest PROPERTIES
    ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python:${PROJECT_SOURCE_DIR}/python;PINNPID_SOURCE_DIR=${PROJECT_SOURCE_DIR};PINNPID_SHARED_DIR=${PINNPID_SHARED_DIR};OMP_NUM_THREADS=1"
    TIMEOUT 1200)
  # The torch-dependent checks (the fixture check and pytest) under every kernel choice torch
  # offers on x86-64: none may depend on the kernels of the CPU it runs on.
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    foreach(_aten default avx2 avx512)
      foreach(_mkl COMPATIBLE AVX2 AVX512)
        add_test(NAME TorchKernels.${_aten}_${_mkl}
          COMMAND ${Python_EXECUTABLE} ${PROJECT_SOURCE_DIR}/python/tests/run_under_kernel_choice.py ${_aten} ${_mkl})
        set_tests_properties(TorchKernels.${_aten}_${_mkl} PROPERTIES
          ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python:${PROJECT_SOURCE_DIR}/python;PINNPID_SOURCE_DIR=${PROJECT_SOURCE_DIR};PINNPID_SHARED_DIR=${PINNPID_SHARED_DIR};OMP_NUM_THREADS=1"
          SKIP_RETURN_CODE 77 TIMEOUT 1200 LABELS torch_kernels)
      endforeach()
    endforeach()
  endif()
endif()

# The C++ suite built for baseline x86-64 (no ISA flags), where the main build has some.
if(PINNPID_RESOLVED_ARCH_FLAGS AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64" AND NOT PINNPID_SANITIZE)
  cmake_host_system_information(RESULT _pinnpid_cores QUERY NUMBER_OF_LOGICAL_CORES)
  add_test(NAME BaselineIsa.CppSuitePassesWithoutArchFlags
    COMMAND ${CMAKE_COMMAND}
      -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
      -DWORK_DIR=${PROJECT_BINARY_DIR}/baseline-isa
      -DGENERATOR=${CMAKE_GENERATOR}
      -DSHARED_DIR=${PINNPID_SHARED_DIR}
      -DBASELINES=${PINNPID_BUILD_BASELINES}
      -DJOBS=${_pinnpid_cores}
      -P ${CMAKE_CURRENT_LIST_DIR}/baseline_isa_test.cmake)
  set_tests_properties(BaselineIsa.CppSuitePassesWithoutArchFlags PROPERTIES TIMEOUT 3000)
endif()
