# The client's own logic, linked against the command's library (radiosity_cli) without a
# server: the one mapping from solve flags to rad::SolveOptions and to StartSolveRequest,
# the count parser of every path-count option, and the summary's wording
# (flag_mapping_test); the rate of convergence the charts report (convergence_test); the
# adaptive elements' chart's curve arithmetic (element_charts_test).
add_executable(flag_mapping_test flag_mapping_test.cc)
target_link_libraries(flag_mapping_test PRIVATE radiosity_cli GTest::gtest_main
                      radiosity_warnings radiosity_test_code)
gtest_discover_tests(flag_mapping_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 60)

add_executable(convergence_test convergence_test.cc)
target_link_libraries(convergence_test PRIVATE radiosity_cli GTest::gtest_main
                      radiosity_warnings radiosity_test_code)
gtest_discover_tests(convergence_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 60)

add_executable(element_charts_test element_charts_test.cc)
target_link_libraries(element_charts_test PRIVATE radiosity_cli GTest::gtest_main
                      radiosity_warnings radiosity_test_code)
gtest_discover_tests(element_charts_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 60)

# The one `radiosity` app (client/app.h) parsed again after Reset(), as the CLI fuzz
# harness parses it.
add_executable(app_test app_test.cc)
target_link_libraries(app_test PRIVATE radiosity_cli GTest::gtest_main radiosity_warnings
                      radiosity_test_code)
gtest_discover_tests(app_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 60)
