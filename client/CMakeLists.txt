# The `radiosity` command. radiosity_client: the client side of the radiosity.v1 API
# (remote_client), also linked by the service tests. radiosity_cli: the command's code, one
# file per command group, so that tests link it: the solve flags and their one mapping to
# the engine's options and the proto (solve_flags), the summary (summary), offline solves
# (local_commands), speed-against-accuracy analyses (analysis_commands) and the rate of
# convergence their charts report (convergence), `solve --server` (remote_solve), the
# management commands (remote_commands) and what those two share to follow a solve
# (remote_watch). radiosity: main() alone.
add_library(radiosity_client STATIC remote_client.cc)
target_include_directories(radiosity_client PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/server)
target_compile_features(radiosity_client PUBLIC cxx_std_20)
target_link_libraries(radiosity_client
  PUBLIC radiosity_engine radiosity_proto gRPC::grpc++
  PRIVATE radiosity_warnings)

add_library(radiosity_cli STATIC
  console.cc solve_flags.cc summary.cc local_commands.cc analysis_commands.cc
  chart_util.cc convergence.cc element_charts.cc remote_watch.cc remote_solve.cc remote_commands.cc)
target_link_libraries(radiosity_cli
  PUBLIC radiosity_client radiosity_engine CLI11::CLI11
  PRIVATE radiosity_warnings)

add_executable(radiosity radiosity_main.cc)
target_link_libraries(radiosity PRIVATE radiosity_cli radiosity_warnings)
