# The C++ reference loop of bench/bench_visp_reference.py, built against the system's ViSP:
#   cmake -S bench -B build/bench && cmake --build build/bench
# A benchmark only: not part of the vsp package, never installed.
cmake_minimum_required(VERSION 3.15...3.30)
project(vsp_bench LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(VISP REQUIRED COMPONENTS visp_core visp_io visp_detection visp_robot visp_visual_features visp_vs)
add_executable(visp_reference_loop visp_reference_loop.cpp)
target_compile_features(visp_reference_loop PRIVATE cxx_std_17)
target_include_directories(visp_reference_loop PRIVATE ${VISP_INCLUDE_DIRS})
target_link_libraries(visp_reference_loop PRIVATE ${VISP_LIBRARIES})
