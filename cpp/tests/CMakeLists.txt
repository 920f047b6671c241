# The C++ tests (doctest, Debian's doctest-dev or any doctest CMake package): run with ctest.
# - morphik_tests: the library alone (weights, encoding and forward pass, the Solver on imported chains, bad input,
#   no heap allocation on the tracking path); no Pinocchio.
# - morphik_pinocchio_tests: the header-only Pinocchio import and end-to-end solves judged by Pinocchio's FK.
# Parity fixtures come from tests/test_cpp_fixtures.py (Python), run by ctest first when a Python with morphik is
# found (MORPHIK_PARITY_TESTS); the parity tests are skipped otherwise.
find_package(doctest CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)
find_package(example-robot-data CONFIG REQUIRED)  # EXAMPLE_ROBOT_DATA_MODEL_DIR: Panda, UR5, xArm7

set(MORPHIK_FIXTURE_DIR "${CMAKE_BINARY_DIR}/fixtures")
set(_parity_default OFF)
if(Python_Interpreter_FOUND)
  execute_process(COMMAND "${Python_EXECUTABLE}" -c "import morphik, pytest, torch"
                  RESULT_VARIABLE _morphik_py OUTPUT_QUIET ERROR_QUIET)
  if(_morphik_py EQUAL 0)
    set(_parity_default ON)
  endif()
endif()
option(MORPHIK_PARITY_TESTS "ctest writes the parity fixtures with Python (tests/test_cpp_fixtures.py)" ${_parity_default})

if(MORPHIK_BUILD_TESTS)
  add_executable(morphik_tests test_main.cpp test_weights.cpp test_solver.cpp)
  target_link_libraries(morphik_tests PRIVATE morphik doctest::doctest)
  target_compile_options(morphik_tests PRIVATE ${MORPHIK_OPT} -Wall -Wextra)

  add_executable(morphik_pinocchio_tests test_main.cpp test_pinocchio.cpp)
  target_link_libraries(morphik_pinocchio_tests PRIVATE morphik pinocchio::pinocchio doctest::doctest
                        example-robot-data::example-robot-data)
  target_compile_options(morphik_pinocchio_tests PRIVATE ${MORPHIK_OPT} -Wall -Wextra)

  set(_env "MORPHIK_CPP_FIXTURES=${MORPHIK_FIXTURE_DIR}")
  add_test(NAME morphik_tests COMMAND morphik_tests)
  add_test(NAME morphik_pinocchio_tests COMMAND morphik_pinocchio_tests)
  set_tests_properties(morphik_tests morphik_pinocchio_tests PROPERTIES ENVIRONMENT "${_env}")
  if(MORPHIK_PARITY_TESTS)
    add_test(NAME cpp_fixtures
             COMMAND "${Python_EXECUTABLE}" -m pytest -q -p no:cacheprovider tests/test_cpp_fixtures.py
             WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
    set_tests_properties(cpp_fixtures PROPERTIES ENVIRONMENT "${_env};OMP_NUM_THREADS=1" FIXTURES_SETUP parity)
    set_tests_properties(morphik_tests morphik_pinocchio_tests PROPERTIES FIXTURES_REQUIRED parity)
  endif()
endif()

if(MORPHIK_BUILD_BENCHMARK)
  add_executable(morphik_bench bench.cpp)
  target_link_libraries(morphik_bench PRIVATE morphik pinocchio::pinocchio example-robot-data::example-robot-data)
  target_compile_options(morphik_bench PRIVATE -O3 -Wall -Wextra)
endif()
