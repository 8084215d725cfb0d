# The tests, laid out by what they test: engine/ the engine library's GoogleTest suites,
# cli/ the `radiosity` command's contract, client/ the client library's own, service/ the
# gRPC service end to end, layout/ the code's structure, fuzz/ the libFuzzer harnesses
# and their replay of the seed corpus, cluster/ one solve over several processes (its MPI
# jobs with RADIOSITY_MPI). Test data shared by them lives in data/.
find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

set(RADIOSITY_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

# The test executables' own code (GoogleTest's macros, set-ups, comparisons) is glue around
# the libraries under test, which keep the build type's optimisation; it is built at -O1
# where the build type asks for more. Most of a test file's compile time is the optimiser's
# (clang 14 with ASan: service_test.cc 17.0 s at -O3 against 13.7 s at -O1, estimator_test.cc
# 9.2 s against 6.9 s), and the heavy work of every test runs in the libraries. Benchmarks,
# the soak generator and the fuzz harnesses do not link it: their speed is what they measure.
add_library(radiosity_test_code INTERFACE)
target_compile_options(radiosity_test_code INTERFACE
  $<$<CONFIG:Release,RelWithDebInfo>:-O1>)

add_subdirectory(engine)
add_subdirectory(cli)
add_subdirectory(client)
add_subdirectory(service)
add_subdirectory(soak)
add_subdirectory(fuzz)
add_subdirectory(view)
add_subdirectory(cluster)

# The layout's contract: no include cycle inside server/engine or server/service.
add_test(NAME layout.include_graph_has_no_cycle
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/layout/include_graph.sh ${PROJECT_SOURCE_DIR})
