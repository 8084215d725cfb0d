# radiosity-soak: a load generator against a real radiosity-server process (README, "Soak
# and load"). ctest runs 60 s of it at a size a 2-core CI machine holds (label `soak`, so
# that `ctest -LE soak` skips it); the closing note's run is 10 minutes of 8 x 64.
add_executable(radiosity-soak radiosity_soak.cc)
target_compile_definitions(radiosity-soak PRIVATE
  RADIOSITY_SOAK_DATA="${RADIOSITY_TEST_DATA_DIR}")
target_link_libraries(radiosity-soak PRIVATE radiosity_server_process radiosity_client
                      radiosity_proto CLI11::CLI11 PkgConfig::HTTPLIB radiosity_warnings)
add_dependencies(radiosity-soak radiosity-server)

# Under a sanitizer the server's RSS is the runtime's (ASan's quarantine keeps freed memory
# back, up to 256 MiB; shadow memory grows with every page touched), so its growth says
# nothing about ours: it is not checked there (a negative limit), the other checks stay.
set(soak_rss_growth 20)
if(NOT RADIOSITY_SANITIZE STREQUAL "")
  set(soak_rss_growth -1)
endif()
add_test(NAME soak.load_60s
  COMMAND radiosity-soak --duration 60 --solves 3 --watchers 8 --phase 5 --stall 2
          --max-rss-growth ${soak_rss_growth}
          --server-bin $<TARGET_FILE:radiosity-server>
          --server-log ${CMAKE_CURRENT_BINARY_DIR}/soak-server.log
          --json ${CMAKE_CURRENT_BINARY_DIR}/soak.json)
set_tests_properties(soak.load_60s PROPERTIES LABELS soak TIMEOUT 180)

# The checks can fail: a server killed in the middle of a run, bad flags.
add_test(NAME soak.checks_fail_on_a_crash_and_bad_flags
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/soak_checks_test.sh
          $<TARGET_FILE:radiosity-soak> $<TARGET_FILE:radiosity-server>
          ${CMAKE_CURRENT_BINARY_DIR}/checks)
set_tests_properties(soak.checks_fail_on_a_crash_and_bad_flags PROPERTIES LABELS soak
                     TIMEOUT 120)
