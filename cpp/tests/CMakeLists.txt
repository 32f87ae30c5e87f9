find_package(GTest REQUIRED)
include(GoogleTest)

# pinnpid_add_gtest(NAME SOURCES src... [LIBS lib...]): one GoogleTest binary, each test case
# registered with ctest. Test binaries get PINNPID_SOURCE_DIR / PINNPID_SHARED_DIR so that they
# can find committed models and the optional ../shared peer data.
# TIMING: real-clock tests, labelled "timing" and run alone (RUN_SERIAL), so that the rest of
# the suite does not compete for the cores while they measure.
# CI_SANITIZE: also built and run under ASan + UBSan by Sanitizers.CoreSuitesUnderAsanAndUbsan
# (integration/tests.cmake), labelled "ci_sanitize"; the binary is listed in the global
# property PINNPID_CI_SANITIZE_TARGETS.
# Every other binary (neither TIMING nor CI_SANITIZE) is listed in PINNPID_BASELINE_ISA_TARGETS:
# what BaselineIsa.* builds and runs without ISA flags (integration/tests.cmake).
function(pinnpid_add_gtest name)
  cmake_parse_arguments(ARG "TIMING;CI_SANITIZE" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE pinnpid::pinnpid pinnpid_project_flags GTest::gtest_main ${ARG_LIBS})
  target_compile_definitions(${name} PRIVATE
    PINNPID_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    PINNPID_SHARED_DIR="${PINNPID_SHARED_DIR}"
    PINNPID_BINARY_DIR="${PROJECT_BINARY_DIR}")
  if(ARG_TIMING)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 LABELS timing RUN_SERIAL TRUE)
  elseif(ARG_CI_SANITIZE)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 LABELS ci_sanitize)
    set_property(GLOBAL APPEND PROPERTY PINNPID_CI_SANITIZE_TARGETS ${name})
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
    set_property(GLOBAL APPEND PROPERTY PINNPID_BASELINE_ISA_TARGETS ${name})
  endif()
endfunction()

include(${CMAKE_CURRENT_SOURCE_DIR}/mlp/tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/controller/tests.cmake)
if(PINNPID_BUILD_PLANTS)
  include(${CMAKE_CURRENT_SOURCE_DIR}/plants/tests.cmake)
endif()
if(PINNPID_BUILD_PLANTS AND PINNPID_BUILD_BASELINES)
  include(${CMAKE_CURRENT_SOURCE_DIR}/scenarios/tests.cmake)
endif()
include(${CMAKE_CURRENT_SOURCE_DIR}/reliability/tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/embedded/tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/integration/tests.cmake)
