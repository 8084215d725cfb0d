# The service's API: generated protobuf and gRPC code as one library, linked by the server,
# the client and the tests.
set(RADIOSITY_PROTOS
  ${CMAKE_CURRENT_SOURCE_DIR}/radiosity/v1/radiosity.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/grpc/health/v1/health.proto)

add_library(radiosity_proto STATIC ${RADIOSITY_PROTOS})
protobuf_generate(TARGET radiosity_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET radiosity_proto LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(radiosity_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_compile_features(radiosity_proto PUBLIC cxx_std_20)
target_link_libraries(radiosity_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
