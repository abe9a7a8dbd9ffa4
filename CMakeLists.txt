cmake_minimum_required(VERSION 3.15...3.30)
project(${SKBUILD_PROJECT_NAME} VERSION ${SKBUILD_PROJECT_VERSION} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 CONFIG REQUIRED)
find_package(VISP REQUIRED COMPONENTS visp_core visp_detection visp_vision)

file(GLOB VSP_NATIVE_SOURCES CONFIGURE_DEPENDS native/*.cpp)
pybind11_add_module(_core ${VSP_NATIVE_SOURCES})
# The renderer's rule is defined operation by operation (native/render.hpp): no fused multiply-add.
set_source_files_properties(native/render.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# VISPConfig.cmake overwrites CMAKE_CXX_STANDARD with the standard ViSP itself was built with (and makes it not
# required): the target asks for C++17 on its own (std::optional, __has_include).
target_compile_features(_core PRIVATE cxx_std_17)
target_include_directories(_core PRIVATE ${VISP_INCLUDE_DIRS})
target_link_libraries(_core PRIVATE ${VISP_LIBRARIES})
target_compile_definitions(_core PRIVATE VSP_VERSION_INFO=${PROJECT_VERSION}
                                         VSP_VISP_VERSION="${VISP_VERSION}")
install(TARGETS _core DESTINATION vsp)
