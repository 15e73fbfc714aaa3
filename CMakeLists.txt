# HiRoC: C++ core (plain C++17 libraries under cpp/) and its one Python extension, hiroc._core.
cmake_minimum_required(VERSION 3.18)
project(hiroc LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(HIROC_BUILD_PYTHON "Build the hiroc._core Python extension" ON)
option(BUILD_TESTING "Build the GoogleTest suite under tests/cpp" OFF)

find_package(Threads REQUIRED)

# Warnings are errors in our own code; -O3 so the row kernels vectorize.
function(hiroc_target_options target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Werror -O3 -fopenmp-simd -ffp-contract=off -fno-trapping-math)
endfunction()

add_subdirectory(cpp)

if(HIROC_BUILD_PYTHON)
  find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE WITH_SOABI
    bindings/module.cc
    bindings/tokenize.cc
    bindings/rl.cc
    bindings/tasks.cc
    bindings/sim.cc
    bindings/vec.cc
    bindings/render.cc)
  target_link_libraries(_core PRIVATE hiroc_tokenize hiroc_rl hiroc_tasks hiroc_expert hiroc_vec)
  hiroc_target_options(_core)
  install(TARGETS _core DESTINATION hiroc)
endif()

if(BUILD_TESTING)
  enable_testing()
  add_subdirectory(tests/cpp)
endif()
