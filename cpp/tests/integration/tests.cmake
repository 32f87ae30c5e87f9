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
  # The exact-model MPC's clockless runs that both bar checks below compare with, once for this
  # build (tools/control_bars.py, MpcBaselines): beside other tests, not in the timed check's
  # serial window.
  # Every Python entry's environment: the module from this build dir first on the path,
  # whatever .pth says; one OpenMP thread.
  set(_pinnpid_python_env "PYTHONPATH=${PROJECT_BINARY_DIR}/python;PINNPID_SOURCE_DIR=${PROJECT_SOURCE_DIR};OMP_NUM_THREADS=1")
  set(_pinnpid_mpc_baselines "${PROJECT_BINARY_DIR}/control-bars/mpc-baselines.json")
  set(_pinnpid_bars_env "${_pinnpid_python_env};PINNPID_BARS_MPC_BASELINES=${_pinnpid_mpc_baselines}")
  add_test(NAME ControlBars.ExactModelMpcBaselines
    COMMAND ${Python_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/control_bars.py --write-mpc-baselines ${_pinnpid_mpc_baselines})
  set_tests_properties(ControlBars.ExactModelMpcBaselines PROPERTIES
    ENVIRONMENT "${_pinnpid_python_env}" FIXTURES_SETUP control_bars_mpc TIMEOUT 1200)
  add_test(NAME pytest
    COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${PROJECT_SOURCE_DIR}/python/tests)
  set_tests_properties(pytest PROPERTIES
    ENVIRONMENT "${_pinnpid_bars_env};PINNPID_SHARED_DIR=${PINNPID_SHARED_DIR}"
    FIXTURES_REQUIRED control_bars_mpc TIMEOUT 1200)
  # Issue 15's bars at the time budgets (python/tests/timed_control_bars.py): the wall clock
  # decides the controller's iterations, so nothing else may run beside it. -rs: a budget's
  # check that skips names the machine's measured speed in the log.
  add_test(NAME ControlBars.TimedAtTheBudgets
    COMMAND ${Python_EXECUTABLE} -m pytest -q -rs -p no:cacheprovider ${PROJECT_SOURCE_DIR}/python/tests/timed_control_bars.py)
  set_tests_properties(ControlBars.TimedAtTheBudgets PROPERTIES
    ENVIRONMENT "${_pinnpid_bars_env}"
    FIXTURES_REQUIRED control_bars_mpc TIMEOUT 1200 LABELS timing RUN_SERIAL TRUE)
  # The torch-dependent checks (the fixture check and pytest) under every kernel choice torch
  # makes on an x86-64 CPU: none may depend on the kernels of the CPU it runs on. ATen takes its
  # default (non-vectorised) path only on a CPU without AVX2 and FMA, where MKL has no AVX2 or
  # AVX-512 branch either: those two pairs no CPU makes.
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    foreach(_aten default avx2 avx512)
      foreach(_mkl COMPATIBLE AVX2 AVX512)
        if(_aten STREQUAL "default" AND NOT _mkl STREQUAL "COMPATIBLE")
          continue()
        endif()
        add_test(NAME TorchKernels.${_aten}_${_mkl}
          COMMAND ${Python_EXECUTABLE} ${PROJECT_SOURCE_DIR}/python/tests/run_under_kernel_choice.py ${_aten} ${_mkl})
        set_tests_properties(TorchKernels.${_aten}_${_mkl} PROPERTIES
          ENVIRONMENT "${_pinnpid_python_env};PINNPID_SHARED_DIR=${PINNPID_SHARED_DIR}"
          SKIP_RETURN_CODE 77 TIMEOUT 1200 LABELS torch_kernels)
      endforeach()
    endforeach()
  endif()
endif()

# The same project in build trees of their own (nested_suite_test.cmake), where the main
# build cannot show it. Both trees compile without ISA flags (baseline x86-64: SSE2, no AVX, no
# FMA contraction: the build a user who sets no flags or ships a generic binary gets), and
# between them they build every C++ test binary once: the core ones (CI_SANITIZE) in the
# sanitized tree, the rest (PINNPID_BASELINE_ISA_TARGETS) in the other. A binary built in both
# would be the largest part of CI's time.
cmake_host_system_information(RESULT _pinnpid_cores QUERY NUMBER_OF_LOGICAL_CORES)
function(pinnpid_add_nested_suite name work_dir configure sanitize targets ctest_args)
  add_test(NAME ${name}
    COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/${work_dir}
      -DGENERATOR=${CMAKE_GENERATOR} -DJOBS=${_pinnpid_cores} "-DCONFIGURE=${configure}" "-DSANITIZE=${sanitize}"
      "-DTARGETS=${targets}" "-DCTEST=${ctest_args}" -DSANITIZER_ENV=${PROJECT_SOURCE_DIR}/tools/sanitizer_env.sh
      -P ${CMAKE_CURRENT_FUNCTION_LIST_DIR}/nested_suite_test.cmake)
  # No COST to start them first: measured, the two nested builds then compete with each other
  # and the whole suite took 36.5 min instead of 31.5.
  set_tests_properties(${name} PROPERTIES TIMEOUT 3000)
endfunction()
function(pinnpid_nested_targets property out)
  get_property(_targets GLOBAL PROPERTY ${property})
  string(REPLACE ";" "," _targets "${_targets}")
  set(${out} "${_targets}" PARENT_SCOPE)
endfunction()
set(_pinnpid_nested_common "PINNPID_ARCH_FLAGS=,PINNPID_BUILD_PYTHON=OFF,PINNPID_BUILD_BENCH=OFF,PINNPID_SHARED_DIR=${PINNPID_SHARED_DIR}")
if(PINNPID_NESTED_SUITES AND NOT PINNPID_SANITIZE)
  # Both trees compile with clang++ where there is one: a second compiler beside the main
  # build's, and the faster one for these templates (measured: docs/reliability.md, exact and
  # tolerant checks; gcc's no-ISA build is still tested: the wheel below is built so, and pytest
  # runs on it). The ISA tree links the plants, whose SUNDIALS package asks for OpenMP: clang
  # needs libomp there (Debian's libomp-dev, which tools/setup.sh installs), checked below.
  find_program(PINNPID_NESTED_CXX NAMES clang++ DOC "C++ compiler of the nested trees (default: the main build's)")
  set(_pinnpid_nested_cxx "")
  set(_pinnpid_nested_openmp_cxx "")
  if(PINNPID_NESTED_CXX)
    set(_pinnpid_nested_cxx ",CMAKE_CXX_COMPILER=${PINNPID_NESTED_CXX}")
    set(_probe "${PROJECT_BINARY_DIR}/nested-cxx-openmp")
    file(WRITE "${_probe}.cpp" "#include <omp.h>\nint main() { return omp_get_max_threads() > 0 ? 0 : 1; }\n")
    execute_process(COMMAND "${PINNPID_NESTED_CXX}" -fopenmp "${_probe}.cpp" -o "${_probe}"
                    RESULT_VARIABLE _rc OUTPUT_QUIET ERROR_QUIET)
    if(_rc EQUAL 0)
      set(_pinnpid_nested_openmp_cxx "${_pinnpid_nested_cxx}")
    else()
      message(STATUS "pinnpid: ${PINNPID_NESTED_CXX} cannot build OpenMP programs (no libomp): "
                     "the baseline-ISA tree uses ${CMAKE_CXX_COMPILER}")
    endif()
  endif()
  # - the C++ suite without ISA flags, less the core binaries (run in the sanitized tree below,
  #   also without ISA flags), the timing tests (their bounds are for the main build), the tests
  #   that build their own binaries, and the torch fixture check (Python: no ISA flags to drop).
  #   `_NOT_BUILT` are the placeholders gtest_discover_tests registers for the binaries this
  #   tree does not build.
  if(PINNPID_RESOLVED_ARCH_FLAGS AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    pinnpid_nested_targets(PINNPID_BASELINE_ISA_TARGETS _pinnpid_baseline_targets)
    pinnpid_add_nested_suite(BaselineIsa.SuitesBeyondTheCoreWithoutArchFlags baseline-isa
      "CMAKE_BUILD_TYPE=Release,PINNPID_BUILD_BASELINES=${PINNPID_BUILD_BASELINES},${_pinnpid_nested_common}${_pinnpid_nested_openmp_cxx}"
      "" "${_pinnpid_baseline_targets}"
      "-LE,timing|ci_sanitize,-E,consumer_project|WeightFileFuzzer|ThreadSanitizer|Embedded\\.|MlpFixtures|_NOT_BUILT")
  endif()
  # - the controller (its fault-handling tests included), weight-file and MLP suites under ASan +
  #   UBSan (the binaries marked CI_SANITIZE), within CI's time. They need neither the plants
  #   (SUNDIALS) nor Ipopt, so the tree configures without them. With clang (above), the
  #   instrumented controller tests compile 2.2x faster than with g++ (measured on
  #   fault_handling_test.cpp, 100 s against 219 s). The closed-loop fault injection is left out
  #   here (15 CPU minutes instrumented, with CVODE); tools/test.sh --sanitize runs the whole C++
  #   suite so.
  # - `pip install .`: the wheel, built without Ipopt (PINNPID_BUILD_BASELINES=OFF: training and
  #   the controller need only the plants and CVODE), installed into a fresh virtual environment
  #   outside the tree, where a smoke script and the pytest suite run on it (wheel_test.py).
  if(PINNPID_BUILD_PYTHON)
    add_test(NAME Wheel.InstallsIntoAFreshEnvironmentWithoutIpopt
      COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_LIST_DIR}/wheel_test.py --source ${PROJECT_SOURCE_DIR}
        --work ${PROJECT_BINARY_DIR}/wheel-test --jobs ${_pinnpid_cores})
    set_tests_properties(Wheel.InstallsIntoAFreshEnvironmentWithoutIpopt PROPERTIES
      ENVIRONMENT "PINNPID_SHARED_DIR=${PINNPID_SHARED_DIR}" TIMEOUT 3000)
  endif()
  pinnpid_nested_targets(PINNPID_CI_SANITIZE_TARGETS _pinnpid_sanitize_targets)
  set(_pinnpid_sanitize_configure
    "CMAKE_BUILD_TYPE=RelWithDebInfo,PINNPID_BUILD_PLANTS=OFF,PINNPID_BUILD_BASELINES=OFF,${_pinnpid_nested_common}${_pinnpid_nested_cxx}")
  pinnpid_add_nested_suite(Sanitizers.CoreSuitesUnderAsanAndUbsanWithoutArchFlags sanitize-core
    "${_pinnpid_sanitize_configure}" "address,undefined" "${_pinnpid_sanitize_targets}" "-L,ci_sanitize")
endif()
