# The gRPC service over the engine: scenes and solves as server-side resources, streamed
# estimates, live refinement. The engine library stays free of gRPC; everything that
# knows about the API lives here.
add_library(radiosity_service STATIC
  error_status.cc
  exporters.cc
  jobs.cc
  prediction.cc
  proto_convert.cc
  radiosity_service.cc
  reactors.cc
  scene_store.cc
  server.cc
  snapshot.cc
  solve.cc
  state_dir.cc
  state_restore.cc
)
target_include_directories(radiosity_service PUBLIC ${PROJECT_SOURCE_DIR}/server)
target_compile_features(radiosity_service PUBLIC cxx_std_20)
target_link_libraries(radiosity_service
  PUBLIC radiosity_engine radiosity_proto gRPC::grpc++
  PRIVATE gRPC::grpc++_reflection spdlog::spdlog radiosity_warnings)

add_executable(radiosity-server server_main.cc)
target_link_libraries(radiosity-server
  PRIVATE radiosity_service spdlog::spdlog CLI11::CLI11 TBB::tbb radiosity_warnings)
