cmake_minimum_required(VERSION 3.25)
project(orthonav VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(ORTHONAV_BUILD_TESTS "Build the GoogleTest suite" ON)
option(ORTHONAV_BUILD_BENCH "Build the Google Benchmark programs" ON)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d)
find_package(GDAL REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(EXIF REQUIRED IMPORTED_TARGET libexif)
pkg_check_modules(GEOGRAPHICLIB REQUIRED IMPORTED_TARGET geographiclib)

# One warning policy for all of our own code.
add_library(orthonav_warnings INTERFACE)
target_compile_options(orthonav_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
  -Wno-sign-conversion -Werror=return-type)

add_subdirectory(src)
add_subdirectory(apps/orthonav)

if(ORTHONAV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(ORTHONAV_BUILD_BENCH)
  add_subdirectory(bench)
endif()
