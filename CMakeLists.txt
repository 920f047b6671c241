cmake_minimum_required(VERSION 3.18)
project(${SKBUILD_PROJECT_NAME} VERSION ${SKBUILD_PROJECT_VERSION} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

# Eigen 3.4: cmeel-eigen (a build requirement, installed under <site-packages>/cmeel.prefix) or the system's.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import sys, os; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
  OUTPUT_VARIABLE MORPHIK_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE)
list(APPEND CMAKE_PREFIX_PATH ${MORPHIK_CMEEL_PREFIXES})
find_package(Eigen3 3.4 CONFIG REQUIRED)
find_package(Threads REQUIRED)

pybind11_add_module(_core MODULE
  cpp/bindings.cpp
  cpp/src/kinematics.cpp
  cpp/src/canonical.cpp
  cpp/src/dls.cpp
  cpp/src/capsules.cpp)
target_include_directories(_core PRIVATE cpp/include)
target_link_libraries(_core PRIVATE Eigen3::Eigen Threads::Threads)
target_compile_options(_core PRIVATE -O3 -Wall -Wextra)
target_compile_definitions(_core PRIVATE EIGEN_MPL2_ONLY)

install(TARGETS _core DESTINATION morphik)
install(DIRECTORY models/ DESTINATION morphik/models FILES_MATCHING PATTERN "*.pt" PATTERN "*.md")
