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
endif()
