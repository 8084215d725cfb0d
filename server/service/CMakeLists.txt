# The gRPC service over the engine: scenes and solves as server-side resources, streamed
# estimates, live refinement. The engine library stays free of gRPC; everything that
# knows about the API lives here.
add_library(radiosity_service STATIC
  error_status.cc
  exporters.cc
  jobs.cc
  metrics.cc
  metrics_sample.cc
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
if(RADIOSITY_UNITY_BUILD)
  set_target_properties(radiosity_service PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 8)
endif()

# The metrics endpoint (--metrics-listen) over Debian's cpp-httplib, apart from the service
# so that only this library sees HTTP. Debian ships it as a library built with TLS, zlib and
# brotli, and its pkg-config file carries the matching defines (the header's classes differ
# without them).
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
add_library(radiosity_metrics_http STATIC metrics_http.cc)
target_compile_features(radiosity_metrics_http PUBLIC cxx_std_20)
target_link_libraries(radiosity_metrics_http
  PUBLIC radiosity_service
  PRIVATE PkgConfig::HTTPLIB spdlog::spdlog radiosity_warnings)

add_executable(radiosity-server server_main.cc)
target_link_libraries(radiosity-server
  PRIVATE radiosity_service radiosity_metrics_http spdlog::spdlog CLI11::CLI11 TBB::tbb
          radiosity_warnings)
