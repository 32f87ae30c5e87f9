# ctest script: configure the project in a build tree of its own with other cache settings,
# build it (or some of its targets), and run a part of its suite there. Used for the suite
# without ISA flags (BaselineIsa.*) and for the sanitized core suites (Sanitizers.*).
# -D (lists comma-separated):
#   SOURCE_DIR, WORK_DIR, GENERATOR, JOBS
#   CONFIGURE   cache settings, e.g. PINNPID_ARCH_FLAGS=,PINNPID_BUILD_PYTHON=OFF
#   TARGETS     the targets to build (empty: all)
#   CTEST       the arguments that choose the tests, e.g. -L,ci_sanitize
#   SANITIZE    PINNPID_SANITIZE for the tree (optional; not split at commas), and then
#   SANITIZER_ENV  a file of `export NAME="VALUE"` lines to set for its tests
foreach(var SOURCE_DIR WORK_DIR GENERATOR JOBS CONFIGURE CTEST)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "nested_suite_test.cmake: -D${var}= missing")
  endif()
endforeach()
function(run step)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "nested suite in ${WORK_DIR}: ${step} failed (${rc})")
  endif()
endfunction()
string(REPLACE "," ";" configure "${CONFIGURE}")
list(TRANSFORM configure PREPEND "-D")
# A nested tree registers no nested suites of its own.
list(APPEND configure -DPINNPID_NESTED_SUITES=OFF)
if(SANITIZE)
  list(APPEND configure "-DPINNPID_SANITIZE=${SANITIZE}")
endif()
# A tree configured with other settings (an earlier version of this test: another compiler,
# other flags) is made again: CMake keeps a cache's compiler, and these settings are the test.
set(stamp "${WORK_DIR}/nested-suite-configure.txt")
if(EXISTS "${stamp}")
  file(READ "${stamp}" configured)
else()
  set(configured "")
endif()
if(NOT configured STREQUAL "${configure}")
  file(REMOVE_RECURSE "${WORK_DIR}")
  run(configure ${CMAKE_COMMAND} -S "${SOURCE_DIR}" -B "${WORK_DIR}" -G "${GENERATOR}" ${configure})
  file(WRITE "${stamp}" "${configure}")
endif()
set(target_args "")
if(TARGETS)
  string(REPLACE "," ";" target_args "${TARGETS}")
  list(PREPEND target_args --target)
endif()
run(build ${CMAKE_COMMAND} --build "${WORK_DIR}" -j ${JOBS} ${target_args})
if(SANITIZE AND SANITIZER_ENV)
  file(STRINGS "${SANITIZER_ENV}" lines REGEX "^export [A-Z_]+=")
  foreach(line IN LISTS lines)
    string(REGEX REPLACE "^export ([A-Z_]+)=\"?([^\"]*)\"?$" "\\1;\\2" pair "${line}")
    list(GET pair 0 name)
    list(GET pair 1 value)
    set(ENV{${name}} "${value}")
  endforeach()
endif()
string(REPLACE "," ";" ctest_args "${CTEST}")
run(ctest ${CMAKE_CTEST_COMMAND} --test-dir "${WORK_DIR}" --output-on-failure -j ${JOBS} ${ctest_args})
