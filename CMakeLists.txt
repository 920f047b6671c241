cmake_minimum_required(VERSION 3.18)
# One build for the C++ library morphik::morphik (installed with its headers, CMake package and the shipped prior's
# weights) and the Python module morphik._core that links it. Standalone: `cmake -S . -B build` builds the library
# alone (MORPHIK_BUILD_PYTHON defaults ON only under scikit-build).
if(DEFINED SKBUILD_PROJECT_VERSION)
  set(MORPHIK_VERSION ${SKBUILD_PROJECT_VERSION})
else()
  file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/pyproject.toml" _morphik_version REGEX "^version = ")
  string(REGEX REPLACE "^version = \"([^\"]+)\".*" "\\1" MORPHIK_VERSION "${_morphik_version}")
endif()
project(morphik VERSION ${MORPHIK_VERSION} LANGUAGES CXX)

if(SKBUILD)
  set(_morphik_python_default ON)
else()
  set(_morphik_python_default OFF)
endif()
option(MORPHIK_BUILD_PYTHON "Build the pybind11 module morphik._core" ${_morphik_python_default})
option(MORPHIK_BUILD_TESTS "Build the C++ tests (ctest; needs doctest and Pinocchio)" OFF)
option(MORPHIK_BUILD_BENCHMARK "Build the C++ benchmark (needs Pinocchio)" OFF)
option(MORPHIK_SANITIZE "Build with -fsanitize=address,undefined" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(MORPHIK_OPT -O3)
if(MORPHIK_SANITIZE)  # -O1 keeps the instrumented Eigen code quick to build and still fast enough to test
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
  # Eigen switches to its own aligned allocator under ASan; the uninstrumented Pinocchio library does not, and a
  # matrix it allocates would be freed the other way. malloc is 16-byte aligned either way: keep Eigen's choice.
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
  set(MORPHIK_OPT -O1 -g)
endif()

# Eigen 3.4: cmeel-eigen (installed under <site-packages>/cmeel.prefix, e.g. by the pin wheel) or the system's.
find_package(Python COMPONENTS Interpreter)
if(Python_Interpreter_FOUND)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
      "import sys, os; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
    OUTPUT_VARIABLE MORPHIK_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE)
  list(APPEND CMAKE_PREFIX_PATH ${MORPHIK_CMEEL_PREFIXES})
endif()
find_package(Eigen3 3.4 CONFIG REQUIRED)
find_package(Threads REQUIRED)

# Install layout: inside the Python package for a wheel, a plain prefix otherwise. The library finds the weights
# at <libdir>/../models (wheel) or <libdir>/../share/morphik/models (prefix), and so does the build tree.
if(SKBUILD)
  set(MORPHIK_LIBDIR morphik/lib)
  set(MORPHIK_INCLUDEDIR morphik/include)
  set(MORPHIK_CMAKEDIR morphik/lib/cmake/morphik)
  set(MORPHIK_MODELDIR morphik/models)
else()
  set(MORPHIK_LIBDIR lib)
  set(MORPHIK_INCLUDEDIR include)
  set(MORPHIK_CMAKEDIR lib/cmake/morphik)
  set(MORPHIK_MODELDIR share/morphik/models)
endif()
set(MORPHIK_WEIGHTS "${CMAKE_CURRENT_SOURCE_DIR}/models/morphik-cpu-fast.safetensors")

add_library(morphik SHARED
  cpp/src/kinematics.cpp
  cpp/src/canonical.cpp
  cpp/src/dls.cpp
  cpp/src/pipeline.cpp
  cpp/src/parallel.cpp
  cpp/src/capsules.cpp
  cpp/src/onestep.cpp
  cpp/src/symmetry.cpp
  cpp/src/chain.cpp
  cpp/src/weights.cpp
  cpp/src/solver.cpp)
add_library(morphik::morphik ALIAS morphik)
target_include_directories(morphik PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:${MORPHIK_INCLUDEDIR}>)
target_link_libraries(morphik PUBLIC Eigen3::Eigen Threads::Threads PRIVATE ${CMAKE_DL_LIBS})
target_compile_options(morphik PRIVATE ${MORPHIK_OPT} -Wall -Wextra)
target_compile_definitions(morphik PRIVATE EIGEN_MPL2_ONLY)
set_target_properties(morphik PROPERTIES LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/lib" EXPORT_NAME morphik)
file(MAKE_DIRECTORY "${CMAKE_BINARY_DIR}/models")
configure_file("${MORPHIK_WEIGHTS}" "${CMAKE_BINARY_DIR}/models/morphik-cpu-fast.safetensors" COPYONLY)

# The one-step network's kernels (cpp/src/onestep_kernels.cpp), compiled once per instruction set with Eigen's
# namespace renamed per variant so their inline code never merges; onestep.cpp picks one at run time.
set(_morphik_isas generic)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  list(APPEND _morphik_isas avx2 avx512)
endif()
set(MORPHIK_ONESTEP_ISAS "${_morphik_isas}" CACHE STRING "instruction sets of the forward pass's kernels (generic first)")
if(MORPHIK_SANITIZE)  # the generic kernels only: EIGEN_MALLOC_ALREADY_ALIGNED holds for 16-byte alignment
  set(MORPHIK_ONESTEP_ISAS generic)
endif()
set(MORPHIK_ISA_FLAGS_avx2 -mavx2 -mfma -mf16c)
set(MORPHIK_ISA_FLAGS_avx512 -mavx2 -mfma -mf16c -mavx512f -mavx512dq -mavx512vl -mavx512bw -mavx512vnni)
foreach(isa IN LISTS MORPHIK_ONESTEP_ISAS)
  add_library(onestep_${isa} OBJECT cpp/src/onestep_kernels.cpp)
  set_target_properties(onestep_${isa} PROPERTIES POSITION_INDEPENDENT_CODE ON CXX_VISIBILITY_PRESET hidden)
  target_include_directories(onestep_${isa} PRIVATE cpp/include)
  target_link_libraries(onestep_${isa} PRIVATE Eigen3::Eigen)
  target_compile_options(onestep_${isa} PRIVATE ${MORPHIK_OPT} -Wall -Wextra ${MORPHIK_ISA_FLAGS_${isa}})
  target_compile_definitions(onestep_${isa} PRIVATE EIGEN_MPL2_ONLY MORPHIK_ISA=${isa} Eigen=Eigen_${isa})
  target_sources(morphik PRIVATE $<TARGET_OBJECTS:onestep_${isa}>)
  target_compile_definitions(morphik PRIVATE MORPHIK_ONESTEP_HAS_${isa})
endforeach()

if(MORPHIK_BUILD_PYTHON)
  find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE cpp/bindings.cpp)
  target_link_libraries(_core PRIVATE morphik)
  target_compile_options(_core PRIVATE -O3 -Wall -Wextra)
  target_compile_definitions(_core PRIVATE EIGEN_MPL2_ONLY)
  set_target_properties(_core PROPERTIES INSTALL_RPATH "$ORIGIN/lib")
  install(TARGETS _core DESTINATION morphik)
  install(DIRECTORY models/ DESTINATION morphik/models FILES_MATCHING PATTERN "*.pt" PATTERN "*.md")
endif()

# Install: the library, its headers, the CMake package (relocatable) and the shipped prior's weights.
include(CMakePackageConfigHelpers)
install(TARGETS morphik EXPORT morphikTargets
  LIBRARY DESTINATION ${MORPHIK_LIBDIR} ARCHIVE DESTINATION ${MORPHIK_LIBDIR} RUNTIME DESTINATION ${MORPHIK_LIBDIR})
install(DIRECTORY cpp/include/morphik DESTINATION ${MORPHIK_INCLUDEDIR})
install(EXPORT morphikTargets NAMESPACE morphik:: DESTINATION ${MORPHIK_CMAKEDIR})
configure_package_config_file(cmake/morphikConfig.cmake.in "${CMAKE_BINARY_DIR}/morphikConfig.cmake"
  INSTALL_DESTINATION ${MORPHIK_CMAKEDIR} PATH_VARS MORPHIK_MODELDIR)
write_basic_package_version_file("${CMAKE_BINARY_DIR}/morphikConfigVersion.cmake" COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_BINARY_DIR}/morphikConfig.cmake" "${CMAKE_BINARY_DIR}/morphikConfigVersion.cmake"
  DESTINATION ${MORPHIK_CMAKEDIR})
install(FILES "${MORPHIK_WEIGHTS}" DESTINATION ${MORPHIK_MODELDIR})

if(MORPHIK_BUILD_TESTS)
  enable_testing()
endif()
if(MORPHIK_BUILD_TESTS OR MORPHIK_BUILD_BENCHMARK)
  add_subdirectory(cpp/tests)
endif()
