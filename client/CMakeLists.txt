# The `radiosity` command. radiosity_client: the client side of the radiosity.v1 API
# (remote_client), also linked by the service tests. radiosity_cli: the command's code, one
# file per command group, so that tests link it: the solve flags and their one mapping to
# the engine's options and the proto (solve_flags), the summary (summary), offline solves
# (local_commands), speed-against-accuracy analyses (analysis_commands) and the rate of
# convergence their charts report (convergence), `solve --server` (remote_solve), the
# management commands (remote_commands) and what those two share to follow a solve
# (remote_watch), `view`, the bridge to a browser (view_command), and the one CLI11 app
# with all of them (app), which main() and the CLI fuzz harness share. radiosity: main()
# alone.
add_library(radiosity_client STATIC remote_client.cc)
target_include_directories(radiosity_client PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/server)
target_compile_features(radiosity_client PUBLIC cxx_std_20)
target_link_libraries(radiosity_client
  PUBLIC radiosity_engine radiosity_proto gRPC::grpc++
  PRIVATE radiosity_warnings)

add_library(radiosity_cli STATIC
  console.cc solve_flags.cc summary.cc local_commands.cc analysis_commands.cc
  chart_util.cc convergence.cc element_charts.cc remote_watch.cc remote_solve.cc remote_commands.cc
  view_command.cc app.cc)
target_link_libraries(radiosity_cli
  PUBLIC radiosity_client radiosity_engine CLI11::CLI11
  PRIVATE radiosity_warnings PkgConfig::HTTPLIB)
if(RADIOSITY_UNITY_BUILD)
  set_target_properties(radiosity_cli PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 8)
  # A .cc file included into a unity source counts as a header for gcc, which then warns
  # that a class it defines (AnalysisCommands) has fields of its own anonymous types.
  target_compile_options(radiosity_cli PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-subobject-linkage>)
endif()

# With RADIOSITY_MPI, `radiosity solve` under mpirun is one rank of a solve spread over
# the job (mpi_solve.cc on radiosity_cluster).
if(RADIOSITY_MPI)
  target_sources(radiosity_cli PRIVATE mpi_solve.cc)
  target_compile_definitions(radiosity_cli PRIVATE RADIOSITY_WITH_MPI)
  target_link_libraries(radiosity_cli PUBLIC radiosity_cluster)
endif()

add_executable(radiosity radiosity_main.cc)
target_link_libraries(radiosity PRIVATE radiosity_cli radiosity_warnings)

# `radiosity view`: its HTTP server (cpp-httplib, as the metrics endpoint's), and the page
# with three.js from web/view's node_modules (`npm ci` there), copied to bin/view/ so that
# nothing is fetched at run time. Without node_modules the command says what is missing.
if(NOT TARGET PkgConfig::HTTPLIB)
  pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
endif()
set(RADIOSITY_VIEW_DIR ${PROJECT_SOURCE_DIR}/web/view)
configure_file(${RADIOSITY_VIEW_DIR}/index.html ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/view/index.html COPYONLY)
configure_file(${RADIOSITY_VIEW_DIR}/view.js ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/view/view.js COPYONLY)
set(RADIOSITY_THREE ${RADIOSITY_VIEW_DIR}/node_modules/three)
if(EXISTS ${RADIOSITY_THREE}/build/three.module.js)
  foreach(f build/three.module.js build/three.core.js examples/jsm/controls/OrbitControls.js)
    get_filename_component(name ${f} NAME)
    configure_file(${RADIOSITY_THREE}/${f} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/view/three/${name} COPYONLY)
  endforeach()
else()
  message(STATUS "web/view/node_modules is missing: `radiosity view` will not start (npm ci in web/view)")
endif()
