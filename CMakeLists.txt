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
  cpp/src/pipeline.cpp
  cpp/src/parallel.cpp
  cpp/src/capsules.cpp
  cpp/src/onestep.cpp
  cpp/src/symmetry.cpp)
target_include_directories(_core PRIVATE cpp/include)
target_link_libraries(_core PRIVATE Eigen3::Eigen Threads::Threads)
target_compile_options(_core PRIVATE -O3 -Wall -Wextra)
target_compile_definitions(_core PRIVATE EIGEN_MPL2_ONLY)

# The one-step network's kernels (cpp/src/onestep_kernels.cpp), compiled once per instruction set with Eigen's
# namespace renamed per variant so their inline code never merges; onestep.cpp picks one at run time.
set(MORPHIK_ONESTEP_ISAS generic)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  list(APPEND MORPHIK_ONESTEP_ISAS avx2 avx512)
endif()
set(MORPHIK_ISA_FLAGS_avx2 -mavx2 -mfma)
set(MORPHIK_ISA_FLAGS_avx512 -mavx2 -mfma -mavx512f -mavx512dq -mavx512vl -mavx512bw)
foreach(isa IN LISTS MORPHIK_ONESTEP_ISAS)
  add_library(onestep_${isa} OBJECT cpp/src/onestep_kernels.cpp)
  set_target_properties(onestep_${isa} PROPERTIES POSITION_INDEPENDENT_CODE ON CXX_VISIBILITY_PRESET hidden)
  target_include_directories(onestep_${isa} PRIVATE cpp/include)
  target_link_libraries(onestep_${isa} PRIVATE Eigen3::Eigen)
  target_compile_options(onestep_${isa} PRIVATE -O3 -Wall -Wextra ${MORPHIK_ISA_FLAGS_${isa}})
  target_compile_definitions(onestep_${isa} PRIVATE EIGEN_MPL2_ONLY MORPHIK_ISA=${isa} Eigen=Eigen_${isa})
  target_sources(_core PRIVATE $<TARGET_OBJECTS:onestep_${isa}>)
  target_compile_definitions(_core PRIVATE MORPHIK_ONESTEP_HAS_${isa})
endforeach()

install(TARGETS _core DESTINATION morphik)
install(DIRECTORY models/ DESTINATION morphik/models FILES_MATCHING PATTERN "*.pt" PATTERN "*.md")
