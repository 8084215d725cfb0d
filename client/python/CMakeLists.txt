# The Python client (package radiosity_client), assembled in the build tree as
# ${CMAKE_BINARY_DIR}/python/radiosity_client: the package's sources copied next to the
# protobuf and gRPC stubs that Debian's protoc and grpc_python_plugin generate from
# proto/ at build time. Its tests run against a real radiosity-server with /usr/bin/python3
# (Debian's python3-grpcio, python3-protobuf and python3-numpy are for that interpreter,
# not for whatever `python3` a user's PATH finds first).
find_program(RADIOSITY_GRPC_PYTHON_PLUGIN grpc_python_plugin PATHS /usr/bin NO_DEFAULT_PATH)
find_program(RADIOSITY_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT RADIOSITY_GRPC_PYTHON_PLUGIN OR NOT RADIOSITY_PYTHON3)
  # CI sets RADIOSITY_REQUIRE_PYTHON=1 so that a missing tool fails the build instead of
  # silently leaving the client and its tests out.
  if("$ENV{RADIOSITY_REQUIRE_PYTHON}" STREQUAL "1")
    message(FATAL_ERROR "RADIOSITY_REQUIRE_PYTHON=1, but /usr/bin/grpc_python_plugin "
                        "(protobuf-compiler-grpc) or /usr/bin/python3 is missing")
  endif()
  message(STATUS "grpc_python_plugin or /usr/bin/python3 not found (Debian: "
                 "protobuf-compiler-grpc, python3): the Python client is not built")
  return()
endif()

set(RADIOSITY_PYTHON_DIR ${CMAKE_BINARY_DIR}/python)
set(package_out ${RADIOSITY_PYTHON_DIR}/radiosity_client)
set(stubs
  ${package_out}/_proto/radiosity_pb2.py ${package_out}/_proto/radiosity_pb2_grpc.py
  ${package_out}/_proto/health_pb2.py ${package_out}/_proto/health_pb2_grpc.py
  ${package_out}/_proto/__init__.py)
set(protos
  ${PROJECT_SOURCE_DIR}/proto/radiosity/v1/radiosity.proto
  ${PROJECT_SOURCE_DIR}/proto/grpc/health/v1/health.proto)
add_custom_command(OUTPUT ${stubs}
  COMMAND ${CMAKE_COMMAND}
          -DPROTOC=$<TARGET_FILE:protobuf::protoc>
          -DPLUGIN=${RADIOSITY_GRPC_PYTHON_PLUGIN}
          -DPROTO_DIR=${PROJECT_SOURCE_DIR}/proto
          -DSTAGING=${CMAKE_CURRENT_BINARY_DIR}/stubs
          -DOUT=${package_out}/_proto
          -P ${CMAKE_CURRENT_SOURCE_DIR}/generate_stubs.cmake
  DEPENDS ${protos} ${CMAKE_CURRENT_SOURCE_DIR}/generate_stubs.cmake
  COMMENT "Generating the Python client's protobuf and gRPC stubs"
  VERBATIM)

# The package's own sources, copied so that the built package is one folder to put on
# PYTHONPATH (and so that an edit reaches it on the next build).
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/radiosity_client/*.py)
set(copied)
foreach(source IN LISTS sources)
  get_filename_component(name ${source} NAME)
  add_custom_command(OUTPUT ${package_out}/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${source} ${package_out}/${name}
    DEPENDS ${source}
    VERBATIM)
  list(APPEND copied ${package_out}/${name})
endforeach()
add_custom_target(radiosity_python ALL DEPENDS ${stubs} ${copied})

if(RADIOSITY_BUILD_TESTS)
  enable_testing()
  # One ctest entry per test class. run_tests.py exits 77 (skipped) when grpcio or numpy
  # is missing, and fails instead when RADIOSITY_REQUIRE_PYTHON=1 (CI).
  set(env
    "PYTHONPATH=${RADIOSITY_PYTHON_DIR}"
    "RADIOSITY_BIN=$<TARGET_FILE_DIR:radiosity-server>"
    "RADIOSITY_DATA=${PROJECT_SOURCE_DIR}/tests/data"
    "RADIOSITY_TLS_DATA=${PROJECT_SOURCE_DIR}/tests/service/data/tls"
    "RADIOSITY_EXAMPLES=${CMAKE_CURRENT_SOURCE_DIR}/examples"
    "RADIOSITY_TEST_OUT=${CMAKE_CURRENT_BINARY_DIR}/test_out"
    "MPLBACKEND=Agg")
  foreach(case Assembler Options Solve Errors Limits Auth Tls Example)
    add_test(NAME python.client.${case}
      COMMAND ${RADIOSITY_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/tests/run_tests.py ${case}Test
      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    set_tests_properties(python.client.${case} PROPERTIES
      ENVIRONMENT "${env}" SKIP_RETURN_CODE 77 TIMEOUT 240)
  endforeach()
  add_test(NAME python.client.RequirePython
    COMMAND ${RADIOSITY_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/tests/require_python_test.py)
endif()
