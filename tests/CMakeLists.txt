# The tests, laid out by what they test: engine/ the engine library's GoogleTest suites,
# cli/ the `radiosity` command's contract, client/ the client library's own, service/ the
# gRPC service end to end, layout/ the code's structure, fuzz/ the libFuzzer harnesses
# and their replay of the seed corpus, cluster/ one solve over several processes (its MPI jobs with RADIOSITY_MPI).
# Test data shared by them lives in data/.
find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

set(RADIOSITY_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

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
