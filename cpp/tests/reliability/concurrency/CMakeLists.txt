# Built by concurrency_tsan.cmake at test time with clang and ThreadSanitizer; not part of the
# main build, which may use another compiler.
cmake_minimum_required(VERSION 3.18)
project(pinnpid_concurrency_tsan LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(Threads REQUIRED)
add_executable(concurrency_check concurrency_check.cpp)
target_include_directories(concurrency_check PRIVATE ${PINNPID_INCLUDE_DIR} ${PINNPID_TEST_DIR})
target_compile_definitions(concurrency_check PRIVATE EIGEN_MAX_ALIGN_BYTES=32)
target_link_libraries(concurrency_check PRIVATE Eigen3::Eigen Threads::Threads)
target_compile_options(concurrency_check PRIVATE -O1 -g -fsanitize=thread)
target_link_options(concurrency_check PRIVATE -fsanitize=thread)
