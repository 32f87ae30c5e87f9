# Embedded targets: the header-only core cross-compiled for aarch64 and run under qemu,
# compared with this (x86) build.
add_executable(pinnpid_core_check ${CMAKE_CURRENT_LIST_DIR}/core_check.cpp)
target_link_libraries(pinnpid_core_check PRIVATE pinnpid::pinnpid pinnpid_project_flags)
# The same with the compiler's FMA contraction off: the core's FMAs are explicit, so the x86 and
# aarch64 builds then do the same operations (README, "Embedding pinnpid").
add_executable(pinnpid_core_check_no_contraction ${CMAKE_CURRENT_LIST_DIR}/core_check.cpp)
target_link_libraries(pinnpid_core_check_no_contraction PRIVATE pinnpid::pinnpid pinnpid_project_flags)
target_compile_options(pinnpid_core_check_no_contraction PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off>)
get_target_property(_pinnpid_eigen_include Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
add_test(NAME Embedded.Aarch64UnderQemuMatchesX86
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/aarch64
                 -DHOST_CHECK=$<TARGET_FILE:pinnpid_core_check>
                 -DHOST_CHECK_NO_CONTRACTION=$<TARGET_FILE:pinnpid_core_check_no_contraction>
                 -DEIGEN_INCLUDE_DIR=${_pinnpid_eigen_include}
                 -P ${CMAKE_CURRENT_LIST_DIR}/embedded_check.cmake)
set_tests_properties(Embedded.Aarch64UnderQemuMatchesX86 PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77)

# Cortex-M7 bare-metal build of one float32 controller step (skipped without arm-none-eabi).
add_test(NAME Embedded.CortexM7FirmwareStepLinksWithoutHeap
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/firmware
                 -DGENERATOR_TOOL=$<TARGET_FILE:pinnpid-weights-to-header> -DEIGEN_INCLUDE_DIR=${_pinnpid_eigen_include}
                 -P ${CMAKE_CURRENT_LIST_DIR}/firmware_check.cmake)
set_tests_properties(Embedded.CortexM7FirmwareStepLinksWithoutHeap PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77)

# Instruction counts of one step (callgrind; skipped without valgrind).
add_executable(pinnpid_step_instructions ${CMAKE_CURRENT_LIST_DIR}/step_instructions.cpp)
target_link_libraries(pinnpid_step_instructions PRIVATE pinnpid::pinnpid pinnpid_project_flags)
add_test(NAME Embedded.InstructionCountsPerIterationAndStep
         COMMAND ${CMAKE_COMMAND} -DTOOL=$<TARGET_FILE:pinnpid_step_instructions> -DMODELS=${PROJECT_SOURCE_DIR}/models
                 -DWORK_DIR=${PROJECT_BINARY_DIR}/callgrind -P ${CMAKE_CURRENT_LIST_DIR}/instruction_counts.cmake)
set_tests_properties(Embedded.InstructionCountsPerIterationAndStep PROPERTIES TIMEOUT 900 SKIP_RETURN_CODE 77)

# The same counts for aarch64, exact, under qemu (skipped without the cross toolchain or qemu).
add_test(NAME Embedded.Aarch64InstructionCountsUnderQemu
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DWORK_DIR=${PROJECT_BINARY_DIR}/aarch64-counts
                 -DEIGEN_INCLUDE_DIR=${_pinnpid_eigen_include} -P ${CMAKE_CURRENT_LIST_DIR}/qemu_instruction_counts.cmake)
set_tests_properties(Embedded.Aarch64InstructionCountsUnderQemu PROPERTIES TIMEOUT 900 SKIP_RETURN_CODE 77)
