# ctest script: the Cortex-M7 firmware build of one float32 controller step (see
# firmware/firmware_step.cpp). Generates the MSD model header with the host's
# pinnpid-weights-to-header, compiles and links with arm-none-eabi-g++ (newlib-nano, no start
# files), fails if the image references malloc, exceptions or RTTI, and reports .text/.data/.bss
# (arm-none-eabi-size) and the largest stack frames (-fstack-usage). Exits 77 (ctest: skipped)
# without the toolchain. -D: SOURCE_DIR, WORK_DIR, GENERATOR_TOOL, EIGEN_INCLUDE_DIR
find_program(ARM_GXX arm-none-eabi-g++)
find_program(ARM_SIZE arm-none-eabi-size)
find_program(ARM_NM arm-none-eabi-nm)
if(NOT ARM_GXX OR NOT ARM_SIZE OR NOT ARM_NM)
  message("SKIP: needs arm-none-eabi-g++ (Debian gcc-arm-none-eabi, libnewlib-arm-none-eabi, libstdc++-arm-none-eabi-newlib)")
  cmake_language(EXIT 77)
endif()
file(REMOVE_RECURSE ${WORK_DIR})
file(MAKE_DIRECTORY ${WORK_DIR})
execute_process(COMMAND ${GENERATOR_TOOL} ${SOURCE_DIR}/models/msd.pinn ${WORK_DIR}/msd_model.hpp --name msd_model --scalar float
                RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "generating the model header failed:\n${log}")
endif()
set(flags -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb -O2 -std=c++17 -fno-exceptions -fno-rtti
          -ffunction-sections -fdata-sections -fstack-usage -fcallgraph-info=su -Wall -Wextra -Werror
          -DPINNPID_NO_FILE_IO -DPINNPID_NO_STD_CLOCK -DEIGEN_NO_MALLOC -DEIGEN_MAX_ALIGN_BYTES=32 -DNDEBUG
          -I${SOURCE_DIR}/cpp/include -isystem ${EIGEN_INCLUDE_DIR} -I${WORK_DIR})
# Any reference to the heap or to exception/RTTI support becomes an undefined symbol.
set(link --specs=nano.specs -nostartfiles -Wl,-e,Reset_Handler -Wl,--gc-sections
         -Wl,--wrap=malloc -Wl,--wrap=free -Wl,--wrap=calloc -Wl,--wrap=realloc -Wl,--wrap=_malloc_r
         -Wl,--wrap=_free_r -Wl,--wrap=_sbrk -Wl,--wrap=__cxa_allocate_exception -Wl,--wrap=__cxa_throw
         -Wl,--wrap=__gxx_personality_v0 -Wl,--wrap=_Znwj -Wl,--wrap=_ZdlPv -Wl,--wrap=_ZdlPvj -lm)
execute_process(COMMAND ${ARM_GXX} ${flags} -c ${SOURCE_DIR}/cpp/tests/embedded/firmware/firmware_step.cpp
                        -o ${WORK_DIR}/firmware_step.o
                WORKING_DIRECTORY ${WORK_DIR} RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "compiling the firmware failed:\n${log}")
endif()
execute_process(COMMAND ${ARM_GXX} -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb ${WORK_DIR}/firmware_step.o
                        ${link} -o ${WORK_DIR}/firmware.elf
                RESULT_VARIABLE rc OUTPUT_VARIABLE log ERROR_VARIABLE log)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "linking the firmware failed (heap, exceptions or RTTI pulled in?):\n${log}")
endif()
execute_process(COMMAND ${ARM_NM} -C ${WORK_DIR}/firmware.elf OUTPUT_VARIABLE symbols)
foreach(forbidden "malloc" "__cxa_" "typeinfo" "__gxx_personality" "operator new")
  string(FIND "${symbols}" "${forbidden}" at)
  if(NOT at EQUAL -1)
    message(FATAL_ERROR "the firmware image contains '${forbidden}'")
  endif()
endforeach()
execute_process(COMMAND ${ARM_SIZE} ${WORK_DIR}/firmware.elf OUTPUT_VARIABLE size_report)
message("arm-none-eabi-size (Cortex-M7, float32 MSD controller, horizon 20):\n${size_report}")
file(GLOB su_files ${WORK_DIR}/*.su)
set(frames "")
foreach(su IN LISTS su_files)
  file(STRINGS ${su} lines)
  list(APPEND frames ${lines})
endforeach()
set(largest 0)
set(step_frame "")
foreach(line IN LISTS frames)
  if(line MATCHES "\t([0-9]+)\t")
    if(CMAKE_MATCH_1 GREATER largest)
      set(largest ${CMAKE_MATCH_1})
      set(largest_line "${line}")
    endif()
  endif()
  if(line MATCHES "pinnpid_firmware_step")
    set(step_frame "${line}")
  endif()
endforeach()
message("stack (-fstack-usage): largest single frame: ${largest_line}")
# The step's worst-case stack: frames summed along the deepest path of its call graph.
find_program(PYTHON3 python3)
file(GLOB ci_files ${WORK_DIR}/*.ci)
if(PYTHON3 AND ci_files)
  execute_process(COMMAND ${PYTHON3} ${SOURCE_DIR}/tools/stack_depth.py pinnpid_firmware_step ${ci_files}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE depth ERROR_VARIABLE depth)
  message("${depth}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "the step's stack has no static bound")
  endif()
endif()
