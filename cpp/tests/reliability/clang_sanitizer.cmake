# For the ctest scripts that build a program with clang and a sanitizer runtime at test time
# (fuzz_test.cmake, concurrency_tsan.cmake). pinnpid_require_clang(FLAGS PROBE_SOURCE) sets
# CLANGXX, or exits 77 (ctest: skipped) with the reason where clang is missing or where
# PROBE_SOURCE (a minimal program for that runtime) does not link with FLAGS. Probing on its own
# rather than matching the real build's log for the flag: every command line in that log contains
# it, so a compile error would be taken for a missing runtime and skipped.
function(pinnpid_require_clang flags probe_source)
  find_program(CLANGXX NAMES clang++ clang++-19 clang++-16 clang++-15 clang++-14)
  if(NOT CLANGXX)
    message("SKIP: no clang++ found (tools/setup.sh installs clang and libclang-rt-dev)")
    cmake_language(EXIT 77)
  endif()
  file(MAKE_DIRECTORY ${WORK_DIR})
  file(WRITE ${WORK_DIR}/probe.cpp "${probe_source}")
  execute_process(COMMAND ${CLANGXX} ${flags} ${WORK_DIR}/probe.cpp -o ${WORK_DIR}/probe
                  RESULT_VARIABLE _pinnpid_probed OUTPUT_VARIABLE _pinnpid_probe_log ERROR_VARIABLE _pinnpid_probe_log)
  if(NOT _pinnpid_probed EQUAL 0)
    message("SKIP: ${CLANGXX} cannot link ${flags} (install libclang-rt-dev)\n${_pinnpid_probe_log}")
    cmake_language(EXIT 77)
  endif()
endfunction()

# Configures the CMake project in SOURCE (one of cpp/tests/reliability/*/) with CLANGXX into
# ${WORK_DIR}/build and builds it; fails naming WHAT and the build log on an error.
function(pinnpid_build_with_clang source what)
  execute_process(COMMAND ${CMAKE_COMMAND} -S ${source} -B ${WORK_DIR}/build -G Ninja
                          -DCMAKE_CXX_COMPILER=${CLANGXX} -DCMAKE_BUILD_TYPE=RelWithDebInfo
                          -DPINNPID_INCLUDE_DIR=${SOURCE_DIR}/cpp/include -DPINNPID_TEST_DIR=${SOURCE_DIR}/cpp/tests
                  RESULT_VARIABLE configured OUTPUT_QUIET)
  if(NOT configured EQUAL 0)
    message(FATAL_ERROR "configuring ${what} failed")
  endif()
  execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/build RESULT_VARIABLE built OUTPUT_VARIABLE log
                  ERROR_VARIABLE log)
  if(NOT built EQUAL 0)
    message(FATAL_ERROR "building ${what} failed:\n${log}")
  endif()
endfunction()
