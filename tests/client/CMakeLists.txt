# The client's own logic, linked against the command's library (radiosity_cli) without a
# server: the one mapping from solve flags to rad::SolveOptions and to StartSolveRequest,
# the count parser of every path-count option, and the summary's wording.
add_executable(flag_mapping_test flag_mapping_test.cc)
target_link_libraries(flag_mapping_test PRIVATE radiosity_cli GTest::gtest_main
                      radiosity_warnings)
gtest_discover_tests(flag_mapping_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 60)
