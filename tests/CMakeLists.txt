# The tests, laid out by what they test: engine/ the engine library's GoogleTest suites,
# cli/ the `radiosity` command's contract, service/ the gRPC service end to end. Test data
# shared by them lives in data/.
find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

set(RADIOSITY_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

add_subdirectory(engine)
add_subdirectory(cli)
add_subdirectory(client)
add_subdirectory(service)
