cmake_minimum_required(VERSION 3.25)
project(radiosity VERSION 0.1.0 LANGUAGES CXX)

# Multithreaded progressive radiosity: a random-walk engine library (server/engine), the
# gRPC service over it (server/), the command-line client (client/) and tests (tests/).

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(RADIOSITY_BUILD_TESTS "Build the GoogleTest suite" ON)

find_package(TBB CONFIG REQUIRED)
find_package(embree 3 CONFIG REQUIRED)
find_package(spdlog CONFIG REQUIRED)
find_package(tinyobjloader CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(STB REQUIRED IMPORTED_TARGET stb)
find_package(gRPC CONFIG REQUIRED)
find_package(Protobuf REQUIRED)

# Warnings for the project's own targets only.
add_library(radiosity_warnings INTERFACE)
target_compile_options(radiosity_warnings INTERFACE -Wall -Wextra)

add_subdirectory(proto)
add_subdirectory(server)
add_subdirectory(client)

if(RADIOSITY_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
