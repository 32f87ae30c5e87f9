# A third-party controller project: it knows pinnpid only through its installed CMake package.
cmake_minimum_required(VERSION 3.18)
project(pinnpid_consumer LANGUAGES C CXX)  # C: SUNDIALS' package config looks for OpenMP_C
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(pinnpid 0.1 REQUIRED CONFIG)

add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE pinnpid::pinnpid pinnpid::plants)
target_compile_options(consumer PRIVATE -Wall -Wextra -Werror)
