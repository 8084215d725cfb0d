# The engine's unit and statistical tests: they link the engine library alone (no gRPC).
# One executable per unit; every TEST becomes its own ctest entry. LABELS: ctest labels
# for all of them (`concurrent`: the suites the TSan run takes, README.md "Fuzzing and
# sanitizers").
#
# The headers most of them include are compiled once, into one precompiled header that
# every one of them reuses (gcc spent 3.5 of estimator_test.cc's 5.6 s on its headers, 2.6 of
# them on GoogleTest's). The target that makes it has the tests' own options and
# dependencies, as a compiler takes a precompiled header only under the options it was made
# with; a test's own definitions (RADIOSITY_TEST_DATA) appear in none of these headers.
add_library(radiosity_engine_test_pch OBJECT test_pch.cc)
target_link_libraries(radiosity_engine_test_pch PRIVATE radiosity_engine GTest::gtest_main
                      radiosity_warnings radiosity_test_code)
target_precompile_headers(radiosity_engine_test_pch PRIVATE
  <gtest/gtest.h> <tbb/task_arena.h>
  <algorithm> <chrono> <cmath> <cstdint> <cstring> <functional> <map> <sstream> <string>
  <vector>
  <engine/builtin_scenes.h> <engine/error.h> <engine/obj_loader.h> <engine/output.h>
  <engine/progressive_solve.h> <engine/solver.h>)
function(radiosity_test name)
  cmake_parse_arguments(ARG "" "" "LABELS" ${ARGN})
  add_executable(${name} ${name}.cc)
  target_precompile_headers(${name} REUSE_FROM radiosity_engine_test_pch)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE RADIOSITY_TEST_DATA="${RADIOSITY_TEST_DATA_DIR}")
  target_link_libraries(${name} PRIVATE radiosity_engine GTest::gtest_main radiosity_warnings
                        radiosity_test_code)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300
                       LABELS "${ARG_LABELS}")
endfunction()

radiosity_test(exact_box_test)
radiosity_test(scene_test)
radiosity_test(sampling_test)
radiosity_test(sobol_test)
radiosity_test(survival_test)
radiosity_test(estimator_test)
radiosity_test(variance_test)
radiosity_test(light_sampling_test)
radiosity_test(determinism_test LABELS concurrent)
radiosity_test(form_factors_test)
radiosity_test(adaptive_test)
radiosity_test(stability_test)
radiosity_test(accumulator_test)
radiosity_test(region_test)
radiosity_test(output_test)
radiosity_test(ray_caster_test)
radiosity_test(progressive_solve_test LABELS concurrent)
radiosity_test(linear_solve_test)
radiosity_test(variance_prediction_test)
radiosity_test(elements_test)
radiosity_test(displayed_error_test)
radiosity_test(checkpoint_test)
radiosity_test(gltf_loader_test)
radiosity_test(gltf_writer_test)
# Reads the exported .glb back with tinygltf itself.
find_package(TinyGLTF CONFIG REQUIRED)
target_link_libraries(gltf_writer_test PRIVATE TinyGLTF::TinyGLTF)

# What checkpoints cost a solve, as a ratio of throughputs measured side by side (a
# benchmark, not a test; README.md, "Checkpoints"). The test only runs it small.
add_executable(checkpoint_bench checkpoint_bench.cc)
target_link_libraries(checkpoint_bench PRIVATE radiosity_engine radiosity_warnings)
add_test(NAME engine.checkpoint_bench_quick COMMAND checkpoint_bench --quick)
set_tests_properties(engine.checkpoint_bench_quick PROPERTIES
  PASS_REGULAR_EXPRESSION "checkpoint_bench: interval 0.01 s, 1 repetitions each")
# The owners' merging cost for the communication model (a benchmark; README.md, "What
# scales and what does not"). The test only runs it small.
add_executable(merge_bench merge_bench.cc)
target_link_libraries(merge_bench PRIVATE radiosity_engine radiosity_warnings)
add_test(NAME engine.merge_bench_quick COMMAND merge_bench --quick)
set_tests_properties(engine.merge_bench_quick PROPERTIES
  PASS_REGULAR_EXPRESSION "merge_bench: one process, 94,224 patches: all of them, .* part by part: .* ns an entry")
radiosity_test(parser_regression_test)
