# A small controller on morphik's C++ API, built against the installed package exactly as the README says:
#   cmake -S examples/cpp -B build/example \
#     -DCMAKE_PREFIX_PATH="$(python -m cmeel cmake);$(python -c 'import morphik; print(morphik.get_cmake_dir())')"
cmake_minimum_required(VERSION 3.18)
project(morphik_controller CXX)
set(CMAKE_CXX_STANDARD 17)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(morphik CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)

add_executable(controller controller.cpp)
target_link_libraries(controller PRIVATE morphik::morphik pinocchio::pinocchio)
