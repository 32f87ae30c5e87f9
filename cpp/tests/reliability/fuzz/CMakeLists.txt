# Built by fuzz_test.cmake at test time with clang (libFuzzer + ASan + UBSan); not part of the
# main build, which may use another compiler.
cmake_minimum_required(VERSION 3.18)
project(pinnpid_fuzz LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(Eigen3 3.4 REQUIRED CONFIG)
add_executable(weight_file_fuzzer weight_file_fuzzer.cpp)
target_include_directories(weight_file_fuzzer PRIVATE ${PINNPID_INCLUDE_DIR})
target_link_libraries(weight_file_fuzzer PRIVATE Eigen3::Eigen)
target_compile_options(weight_file_fuzzer PRIVATE -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
target_link_options(weight_file_fuzzer PRIVATE -fsanitize=fuzzer,address,undefined)
