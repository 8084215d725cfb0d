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

# Sanitizer and fuzzing builds (README.md, "Fuzzing and sanitizers"). RADIOSITY_SANITIZE is a
# -fsanitize= list applied to every target of the project (third-party libraries stay
# uninstrumented): "address,undefined" or "thread". UBSan stops at its first report so that a
# finding fails the test that hit it. RADIOSITY_FUZZ builds the libFuzzer harnesses in
# tests/fuzz (clang only), with ASan and UBSan unless RADIOSITY_SANITIZE says otherwise.
set(RADIOSITY_SANITIZE "" CACHE STRING "Sanitizers for the project's code: address,undefined | thread")
option(RADIOSITY_FUZZ "Build the libFuzzer harnesses (clang)" OFF)
if(RADIOSITY_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "RADIOSITY_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  if(RADIOSITY_SANITIZE STREQUAL "")
    # Also what the tests ask (if(RADIOSITY_SANITIZE)) to size themselves to a slow build.
    set(RADIOSITY_SANITIZE "address,undefined")
  endif()
  # Coverage feedback from the libraries the harnesses call, not only from the harnesses.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(NOT RADIOSITY_SANITIZE STREQUAL "")
  # Frame pointers and line tables for the reports' stacks (the build type sets the
  # optimisation: CI uses Release, which keeps the statistical tests fast under ASan).
  add_compile_options(-fsanitize=${RADIOSITY_SANITIZE} -fno-omit-frame-pointer -gline-tables-only)
  add_link_options(-fsanitize=${RADIOSITY_SANITIZE})
  if(RADIOSITY_SANITIZE MATCHES "undefined")
    add_compile_options(-fno-sanitize-recover=all)
  endif()
  if(RADIOSITY_SANITIZE MATCHES "thread")
    # A pthread_mutex_clocklock TSan sees (tests/sanitizers/tsan_clocklock.cc), linked into
    # every target defined after this point.
    add_library(radiosity_tsan_support OBJECT tests/sanitizers/tsan_clocklock.cc)
    link_libraries(radiosity_tsan_support)
  endif()
endif()

# lld where the compiler takes it: the build links about sixty executables against gRPC,
# protobuf and Embree, and relinking all of them took 29-32 s with GNU ld against 17 s
# with lld in a Release build, 53 s against 24 s with ASan (this 2-core machine, one link
# at a time). RADIOSITY_USE_LLD=OFF keeps the compiler's default linker.
option(RADIOSITY_USE_LLD "Link with lld when the compiler accepts -fuse-ld=lld" ON)
if(RADIOSITY_USE_LLD)
  include(CheckLinkerFlag)
  check_linker_flag(CXX -fuse-ld=lld RADIOSITY_HAVE_LLD)
  if(RADIOSITY_HAVE_LLD)
    add_link_options(-fuse-ld=lld)
  endif()
endif()

# The service's library and the command's compile as unity sources (CMake's UNITY_BUILD,
# up to 8 files each, two per library): each of their files parsed gRPC's, protobuf's and
# CLI11's headers, most of its compile time. The two libraries took 57 s to build instead
# of 127 s (95 s of CPU against 236 s) in a Release build on this 2-core machine. A
# precompiled header per library was slower: each file spent about 6 s loading its 335 MB.
# The engine stays file by file, so that its hot loops are compiled as they were measured.
# RADIOSITY_UNITY_BUILD=OFF compiles the two file by file too.
option(RADIOSITY_UNITY_BUILD "Compile the service and command libraries as unity sources" ON)

find_package(TBB CONFIG REQUIRED)
find_package(embree 3 CONFIG REQUIRED)
find_package(spdlog CONFIG REQUIRED)
find_package(tinyobjloader CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(STB REQUIRED IMPORTED_TARGET stb)
find_package(gRPC CONFIG REQUIRED)
find_package(Protobuf REQUIRED)

# One solve over the ranks of an MPI job (server/cluster; README.md, "Running on many
# processes (MPI)"). On by default where an MPI for C++ is found (Debian: libopenmpi-dev),
# off otherwise, so that a machine without MPI builds as before.
find_package(MPI COMPONENTS CXX)
option(RADIOSITY_MPI "Build the MPI solve (radiosity_cluster)" ${MPI_CXX_FOUND})
if(RADIOSITY_MPI AND NOT MPI_CXX_FOUND)
  message(FATAL_ERROR "RADIOSITY_MPI is on but no MPI was found: install libopenmpi-dev openmpi-bin, or configure with -DRADIOSITY_MPI=OFF")
endif()

# Warnings for the project's own targets only.
add_library(radiosity_warnings INTERFACE)
target_compile_options(radiosity_warnings INTERFACE -Wall -Wextra)

add_subdirectory(proto)
add_subdirectory(server)
if(RADIOSITY_MPI)
  add_subdirectory(server/cluster)
endif()
add_subdirectory(client)
add_subdirectory(client/python)  # the Python client, package radiosity_client

if(RADIOSITY_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
  if(NOT RADIOSITY_SANITIZE STREQUAL "")
    # The benchmarks that no test runs are left out of a sanitizer build's `all`: their
    # figures under a sanitizer mean nothing, and CI's ASan stage builds `all` for the
    # suite (`--target NAME` still builds one).
    foreach(bench service_bench metrics_bench watch_wake_bench)
      if(TARGET ${bench})
        set_target_properties(${bench} PROPERTIES EXCLUDE_FROM_ALL ON)
      endif()
    endforeach()
  endif()
endif()
