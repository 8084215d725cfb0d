# The `radiosity` command: offline solves (local_commands), speed-against-accuracy analyses
# (analysis_commands) and the client of radiosity-server (remote_client, remote_commands).
add_library(radiosity_client STATIC remote_client.cc)
target_include_directories(radiosity_client PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/server)
target_compile_features(radiosity_client PUBLIC cxx_std_20)
target_link_libraries(radiosity_client
  PUBLIC radiosity_engine radiosity_proto gRPC::grpc++
  PRIVATE radiosity_warnings)

add_executable(radiosity radiosity_main.cc local_commands.cc analysis_commands.cc
               remote_commands.cc)
target_include_directories(radiosity PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(radiosity PRIVATE radiosity_engine radiosity_client CLI11::CLI11
                      radiosity_warnings)
