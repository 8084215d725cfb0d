# Service tests: end to end over loopback TCP (and the in-process channel), statistics of
# policy epochs and walk switches against exact answers, variance flags and predicted
# against observed variance, every error code, adaptive solves' streamed mesh against
# the in-process solve; the CLI contract (remote solve gives the same CSV as the local
# one) and the README's demo script; and the service benchmark (built, not run by ctest).
# radiosity_service_test(NAME [LOG_LEVEL spdlog-level]): the server's log level while the
# test runs, warn unless given (see test_main.cc).
#
# The headers they share (gRPC's, GoogleTest's, the service's and the client's) are
# compiled once, into one precompiled header that every suite reuses: gcc spent 7.5 of
# service_test.cc's 14.7 s on them. The target that makes it has the suites' own options and
# dependencies, as a compiler takes a precompiled header only under the options it was
# made with; their own definitions appear in none of these headers.
add_library(radiosity_service_test_pch OBJECT test_pch.cc)
target_include_directories(radiosity_service_test_pch PRIVATE ${PROJECT_SOURCE_DIR}/tests/engine)
target_link_libraries(radiosity_service_test_pch PRIVATE radiosity_service radiosity_client
                      GTest::gtest spdlog::spdlog radiosity_warnings radiosity_test_code)
target_precompile_headers(radiosity_service_test_pch PRIVATE
  <gtest/gtest.h> <grpcpp/grpcpp.h> <spdlog/spdlog.h> <tbb/task_arena.h>
  <algorithm> <atomic> <chrono> <cmath> <cstdint> <cstdio> <fstream> <functional> <future>
  <memory> <sstream> <string> <thread> <vector>
  <client/remote_client.h> <engine/builtin_scenes.h> <engine/obj_loader.h> <engine/solver.h>
  <engine/survival.h> <service/server.h>)
function(radiosity_service_test name)
  cmake_parse_arguments(ARG "" "LOG_LEVEL" "" ${ARGN})
  if(NOT DEFINED ARG_LOG_LEVEL)
    set(ARG_LOG_LEVEL warn)
  endif()
  # One main per log level, compiled once for every suite that uses it.
  set(main radiosity_service_test_main_${ARG_LOG_LEVEL})
  if(NOT TARGET ${main})
    add_library(${main} OBJECT test_main.cc)
    target_compile_definitions(${main} PRIVATE RADIOSITY_TEST_LOG_LEVEL=${ARG_LOG_LEVEL})
    target_link_libraries(${main} PRIVATE GTest::gtest spdlog::spdlog radiosity_warnings
                          radiosity_test_code)
  endif()
  add_executable(${name} ${name}.cc $<TARGET_OBJECTS:${main}>)
  target_precompile_headers(${name} REUSE_FROM radiosity_service_test_pch)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
                             ${PROJECT_SOURCE_DIR}/tests/engine)
  target_compile_definitions(${name} PRIVATE
    RADIOSITY_SERVICE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
  target_link_libraries(${name} PRIVATE radiosity_service radiosity_client GTest::gtest
                        spdlog::spdlog radiosity_warnings radiosity_test_code)
  # `concurrent`: the TSan run takes every service suite (README.md, "Fuzzing and
  # sanitizers").
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120
                       LABELS concurrent)
endfunction()

radiosity_service_test(service_test)
radiosity_service_test(policy_epochs_test)
radiosity_service_test(service_errors_test LOG_LEVEL off)
radiosity_service_test(variance_report_test)
radiosity_service_test(walk_switch_test)
radiosity_service_test(adaptive_service_test)
radiosity_service_test(hardening_test LOG_LEVEL off)
radiosity_service_test(metrics_test LOG_LEVEL off)
target_link_libraries(metrics_test PRIVATE radiosity_metrics_http PkgConfig::HTTPLIB)
add_test(NAME service.metrics_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/metrics_cli_test.sh
          $<TARGET_FILE_DIR:radiosity-server> ${CMAKE_CURRENT_BINARY_DIR}/metrics_cli)
set_tests_properties(service.metrics_cli PROPERTIES TIMEOUT 60)
# The metrics' cost to a solve's rays/s, scraped against idle (built, not run by ctest).
add_executable(metrics_bench metrics_bench.cc)
target_include_directories(metrics_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(metrics_bench PRIVATE
  RADIOSITY_SERVICE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
target_link_libraries(metrics_bench PRIVATE radiosity_metrics_http PkgConfig::HTTPLIB
                      radiosity_client spdlog::spdlog radiosity_warnings)
radiosity_service_test(gltf_export_test)
radiosity_service_test(watch_credit_test LOG_LEVEL off)

add_test(NAME service.cli_remote_solve_same_csv
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_remote_test.sh
          $<TARGET_FILE_DIR:radiosity> ${CMAKE_CURRENT_SOURCE_DIR}/data
          ${CMAKE_CURRENT_BINARY_DIR}/cli_remote)
set_tests_properties(service.cli_remote_solve_same_csv PROPERTIES TIMEOUT 120)
add_test(NAME service.demo_script
  COMMAND bash ${PROJECT_SOURCE_DIR}/client/demo.sh ${CMAKE_CURRENT_BINARY_DIR}/demo
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(service.demo_script PROPERTIES TIMEOUT 120
  ENVIRONMENT "RADIOSITY_BIN=$<TARGET_FILE_DIR:radiosity>")

add_executable(service_bench service_bench.cc)
target_include_directories(service_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(service_bench PRIVATE
  RADIOSITY_SERVICE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
target_link_libraries(service_bench PRIVATE radiosity_service radiosity_client spdlog::spdlog
                      radiosity_warnings)
# --state-dir: scenes and solves survive kill -9 and a restart; a resumed solve's CSV is a
# never-stopped one's; a damaged solve file is named in the log and the rest load.
# Its running solve's budget and scheduled change are sized to the build's speed: the kill
# comes a few seconds after its first million paths, before the change. Under ASan a path
# costs about 2.5 times what it does in Release, and the 2e7-path solve, played twice, took
# 90 s of the clean-clone ASan suite.
if(RADIOSITY_SANITIZE)
  set(state_dir_paths 10000000 7000000)
else()
  set(state_dir_paths 20000000 12000000)
endif()
add_test(NAME service.state_dir_survives_kill
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/state_dir_test.sh
          $<TARGET_FILE_DIR:radiosity> ${RADIOSITY_TEST_DATA_DIR}
          ${CMAKE_CURRENT_BINARY_DIR}/state_dir ${state_dir_paths})
set_tests_properties(service.state_dir_survives_kill PROPERTIES TIMEOUT 300)
# The same for adaptive solves: the grouped scene made again, the mesh and its sums
# restored, the element CSV and PLY a never-stopped solve's.
# Its solve's budget is sized to the build's speed: a sanitizer build plays paths several
# times slower, so half the budget lasts about as long. (A quarter, 5e6, ended before the
# kill in a clean-clone ASan run on an AMD EPYC VM.)
if(RADIOSITY_SANITIZE)
  set(state_dir_adaptive_paths 1e7)
else()
  set(state_dir_adaptive_paths 2e7)
endif()
add_test(NAME service.state_dir_adaptive_survives_kill
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/state_dir_adaptive_test.sh
          $<TARGET_FILE_DIR:radiosity> ${CMAKE_CURRENT_BINARY_DIR}/state_dir_adaptive
          ${state_dir_adaptive_paths})
set_tests_properties(service.state_dir_adaptive_survives_kill PROPERTIES TIMEOUT 300)

# Tests of a real radiosity-server process (tests/soak's ServerProcess): SIGTERM with
# idle, stalled and open calls (drain_test); uploads' memory read from /proc and a request
# that runs out of memory (upload_memory_test).
# ServerProcess is compiled once, for these two and for radiosity-soak (tests/soak).
add_library(radiosity_server_process STATIC ${PROJECT_SOURCE_DIR}/tests/soak/server_process.cc)
target_include_directories(radiosity_server_process PUBLIC ${PROJECT_SOURCE_DIR}/tests/soak)
target_link_libraries(radiosity_server_process PRIVATE radiosity_warnings)
foreach(name drain_test upload_memory_test)
  add_executable(${name} ${name}.cc)
  target_compile_definitions(${name} PRIVATE
    RADIOSITY_SERVER_BIN="$<TARGET_FILE:radiosity-server>"
    RADIOSITY_SERVICE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
  target_link_libraries(${name} PRIVATE radiosity_server_process radiosity_proto
                        GTest::gtest_main radiosity_warnings radiosity_test_code)
  add_dependencies(${name} radiosity-server)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
endforeach()
# What a stalled watcher gets on waking, WatchSolve against WatchSolveWithCredit side by
# side (built, not run by ctest; README, "API overview").
add_executable(watch_wake_bench watch_wake_bench.cc)
target_include_directories(watch_wake_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(watch_wake_bench PRIVATE
  RADIOSITY_SERVICE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
target_link_libraries(watch_wake_bench PRIVATE radiosity_service radiosity_client
                      spdlog::spdlog radiosity_warnings)
