# The `radiosity` command's tests: each runs the built binary (directly, or through a
# script in this folder) and checks its exit status and what it prints or writes.

# The command line's contract: exit status 2 and one clear line for bad input, the
# warnings a user must see, and byte-identical CSV for any thread count.
set(RADIOSITY_BIN $<TARGET_FILE:radiosity>)
add_test(NAME cli.bad_option
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--estimator;foo"
          "-DEXPECT_ERROR=^radiosity: error: --estimator: foo not in {shooting,gathering}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.bad_option_message COMMAND ${RADIOSITY_BIN} solve builtin:cornell --paths 0)
set_tests_properties(cli.bad_option_message PROPERTIES
  PASS_REGULAR_EXPRESSION "radiosity: error: --paths")
add_test(NAME cli.missing_scene_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;no/such/scene.obj"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.bad_policy_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:furnace;--policy;constant:1.5"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.bad_scene_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;${RADIOSITY_TEST_DATA_DIR}/bad_reflectance.obj"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
# A file that cannot be written is a failure of the machine (exit status 1), named with
# the operating system's reason.
add_test(NAME cli.unwritable_csv_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=1
          "-DARGS=solve;builtin:furnace;--paths;2000;--csv;/nonexistent_dir/x.csv"
          "-DEXPECT_ERROR=^radiosity: error: cannot write /nonexistent_dir/x.csv: No such file or directory"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.no_clamp_warning
  COMMAND ${RADIOSITY_BIN} solve builtin:furnace --policy constant:0.1 --no-clamp
          --paths 20000)
set_tests_properties(cli.no_clamp_warning PROPERTIES
  PASS_REGULAR_EXPRESSION "warning: survival policy constant:0.1, unclamped: \\(R\\^2/alpha\\)_ave = 2.5")
add_test(NAME cli.infinite_policy_biased_warning
  COMMAND ${RADIOSITY_BIN} solve builtin:furnace --policy infinite:8 --paths 20000)
set_tests_properties(cli.infinite_policy_biased_warning PROPERTIES
  PASS_REGULAR_EXPRESSION "biased low")
add_test(NAME cli.csv_same_for_any_thread_count
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_det
          -P ${CMAKE_CURRENT_SOURCE_DIR}/csv_determinism.cmake)
add_test(NAME cli.cornell_writes_csv_and_png
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_cornell
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cornell_outputs.cmake)
# glTF in, glTF and EXR out, and the Khronos validator's verdict on the exported files.
add_test(NAME cli.gltf_outputs_validate
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_gltf
          -DDATA=${RADIOSITY_TEST_DATA_DIR} -DTOOLS=${PROJECT_SOURCE_DIR}/tools/gltf
          -P ${CMAKE_CURRENT_SOURCE_DIR}/gltf_outputs.cmake)
set_tests_properties(cli.gltf_outputs_validate PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED: ")
# Gathering with light sampling end to end: the flag reaches the walk (the summary names
# it and counts its shadow rays), and with shooting it is refused as bad input.
add_test(NAME cli.light_sampling_gathering
  COMMAND ${RADIOSITY_BIN} solve builtin:cornell:light=0.05 --estimator gathering
          --light-sampling --paths 20000 --threads 2)
set_tests_properties(cli.light_sampling_gathering PROPERTIES
  PASS_REGULAR_EXPRESSION "estimator gathering with light sampling.*shadow rays [1-9][0-9]* \\(")
add_test(NAME cli.light_sampling_refused_with_shooting
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--light-sampling"
          "-DEXPECT_ERROR=^radiosity: error: --light-sampling needs --estimator gathering"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
# Quasi-random paths are for shooting: asked for with gathering, bad input.
add_test(NAME cli.rqmc_refused_with_gathering
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--estimator;gathering;--sampler;rqmc"
          "-DEXPECT_ERROR=^radiosity: error: the rqmc sampler is for shooting only"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
# Adaptive elements: outputs and determinism, and the walks they cannot bin refused.
add_test(NAME cli.adaptive_outputs
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_adaptive
          -P ${CMAKE_CURRENT_SOURCE_DIR}/adaptive_outputs.cmake)
add_test(NAME cli.adaptive_refused_with_gathering
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--adaptive;--estimator;gathering"
          "-DEXPECT_ERROR=^radiosity: error: --adaptive needs the shooting estimator"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.adaptive_refused_with_discrete_transitions
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--adaptive;--transition;discrete"
          "-DEXPECT_ERROR=^radiosity: error: --adaptive needs continuous transitions"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.max_patches_needs_adaptive
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--max-patches;500"
          "-DEXPECT_ERROR=^radiosity: error: --max-patches needs --adaptive"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.adaptive_budget_below_the_start
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:cornell;--adaptive;--max-patches;5"
          "-DEXPECT_ERROR=^radiosity: error: adaptive elements: the scene starts with [0-9]+ elements, more than the budget of 5"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.bench_prints_machine_line
  COMMAND ${RADIOSITY_BIN} bench builtin:furnace --rays 20000 --repetitions 1)
set_tests_properties(cli.bench_prints_machine_line PROPERTIES
  PASS_REGULAR_EXPRESSION "bench: raw_1t=[0-9]+ walk_1t=[0-9]+ raw_2t=[0-9]+ walk_2t=[0-9]+ rqmc_1t=[0-9]+ rqmc_2t=[0-9]+")

# Speed against accuracy: the variance flags of every solve and the analysis commands.
add_test(NAME cli.solve_flags_infinite_variance
  COMMAND ${RADIOSITY_BIN} solve builtin:furnace --policy constant:0.2 --no-clamp --paths 20000)
set_tests_properties(cli.solve_flags_infinite_variance PROPERTIES
  PASS_REGULAR_EXPRESSION "warning: policy constant:0.2, unclamped: the variance of this policy is INFINITE: spectral radius of diag\\(R\\^2/alpha\\) F = 1.25")
add_test(NAME cli.solve_flags_unreliable_variance
  COMMAND ${RADIOSITY_BIN} solve builtin:furnace --policy constant:0.3 --paths 20000)
set_tests_properties(cli.solve_flags_unreliable_variance PROPERTIES
  PASS_REGULAR_EXPRESSION "variance UNRELIABLE \\(rho 0.83")
add_test(NAME cli.solve_adaptive_on_region
  COMMAND ${RADIOSITY_BIN} solve builtin:rooms --max-edge 0.25 --region material:far_wall
          --policy importance-driven:material:far_wall --paths 50000)
set_tests_properties(cli.solve_adaptive_on_region PROPERTIES
  PASS_REGULAR_EXPRESSION "region material:far_wall: 64 patches, relative standard error")
add_test(NAME cli.solve_radiosity_driven_pilot
  COMMAND ${RADIOSITY_BIN} solve builtin:box --estimator gathering --policy radiosity-driven
          --paths 60000)
set_tests_properties(cli.solve_radiosity_driven_pilot PROPERTIES
  PASS_REGULAR_EXPRESSION "6000 pilot paths \\(shooting, alpha = R\\) gave the coarse solution")
add_test(NAME cli.reference
  COMMAND ${RADIOSITY_BIN} reference builtin:box --rays-per-patch 20000 --check)
set_tests_properties(cli.reference PROPERTIES
  PASS_REGULAR_EXPRESSION "6 patches; 20000 rays per patch.*estimated relative RMS error of the reference: ")
add_test(NAME cli.predict_infinite_variance
  COMMAND ${RADIOSITY_BIN} predict builtin:furnace --policy constant:0.1 --no-clamp)
set_tests_properties(cli.predict_infinite_variance PROPERTIES
  PASS_REGULAR_EXPRESSION "spectral radius rho\\(diag\\(R\\^2/alpha\\) F\\) +2.5000.*INFINITE")
# The prediction and a measurement agree: with 400k paths the area-weighted mean of the
# measured/predicted ratio has a relative standard error below 1%; 0.95-1.05 is > 5 of them.
add_test(NAME cli.predict_matches_measurement
  COMMAND ${RADIOSITY_BIN} predict builtin:box:w=1,h=0.8,d=1.3 --rays-per-patch 50000
          --measure 400000)
set_tests_properties(cli.predict_matches_measurement PROPERTIES
  PASS_REGULAR_EXPRESSION "area-weighted mean (0\\.9[5-9]|1\\.0[0-4])")
add_test(NAME cli.chart_writes_csv_and_png
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_chart
          -P ${CMAKE_CURRENT_SOURCE_DIR}/chart_outputs.cmake)
add_test(NAME cli.charts_adaptive_writes_its_files
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_charts_adaptive
          -P ${CMAKE_CURRENT_SOURCE_DIR}/adaptive_chart_outputs.cmake)
set_tests_properties(cli.charts_adaptive_writes_its_files PROPERTIES TIMEOUT 120)
# A chart method names its sampler: shooting-random is pseudo-random shooting, and its
# row carries a slope; a method of no known form is refused, before any reference is
# built, with the forms listed.
add_test(NAME cli.chart_shooting_random
  COMMAND ${RADIOSITY_BIN} chart builtin:box --seconds 0.3 --reference-rays 20000
          --method shooting-random/reflectance --out ${CMAKE_CURRENT_BINARY_DIR}/cli_chart_random
          --name box)
set_tests_properties(cli.chart_shooting_random PROPERTIES
  PASS_REGULAR_EXPRESSION "\\| shooting-random/reflectance \\| [0-9]+ \\|[^\n]*\\| -?[0-9]+\\.[0-9][0-9] \\| [^|]+ \\| [^|]+ \\|\n")
add_test(NAME cli.chart_bad_method_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=chart;builtin:box;--method;shooting-qmc/reflectance"
          "-DEXPECT_ERROR=^radiosity: error: method 'shooting-qmc/reflectance': expected shooting/POLICY \\(quasi-random paths\\), shooting-random/POLICY \\(pseudo-random\\), gathering/POLICY, gathering-area/POLICY or gathering-light/POLICY"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)

# Counts of paths in floating form (defect 8): every path-count option takes an exact
# integer written as 2e4 or 2.5e6, and refuses a non-integer or an out-of-range count with
# exit status 2 and one line naming the option.
add_test(NAME cli.paths_in_floating_form
  COMMAND ${RADIOSITY_BIN} solve builtin:furnace --paths 2e4)
set_tests_properties(cli.paths_in_floating_form PROPERTIES
  PASS_REGULAR_EXPRESSION "paths 20000, rays")
add_test(NAME cli.paths_not_whole_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:furnace;--paths;2.5"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.paths_not_whole_message
  COMMAND ${RADIOSITY_BIN} solve builtin:furnace --paths 2.5)
set_tests_properties(cli.paths_not_whole_message PROPERTIES
  PASS_REGULAR_EXPRESSION "radiosity: error: --paths: 2.5 is not a whole number")
add_test(NAME cli.paths_out_of_range_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:furnace;--paths;1e14"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.paths_fraction_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:furnace;--paths;1e-3"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.batch_paths_not_whole_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=solve;builtin:furnace;--server;127.0.0.1:1;--batch-paths;2.5"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.refine_paths_not_whole_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=refine;solve-1;--server;127.0.0.1:1;--paths;2.5"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)
add_test(NAME cli.refine_at_paths_not_whole_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=${RADIOSITY_BIN} -DEXPECT_RC=2
          "-DARGS=refine;solve-1;--server;127.0.0.1:1;--policy;reflectance;--at-paths;1e-1"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake)

# Checkpoints: killed with kill -9 and resumed, or stopped by a time budget and resumed,
# the CSV is the uninterrupted run's, byte for byte; other options and damaged files are
# refused by name.
add_test(NAME cli.checkpoint_resume_same_csv
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/checkpoint_resume.sh ${RADIOSITY_BIN}
          ${CMAKE_CURRENT_BINARY_DIR}/cli_checkpoint)
set_tests_properties(cli.checkpoint_resume_same_csv PROPERTIES TIMEOUT 180)
# The same for adaptive elements: the element CSV and the leaf mesh's PLY.
add_test(NAME cli.checkpoint_resume_adaptive_same_csv_and_ply
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/checkpoint_resume.sh ${RADIOSITY_BIN}
          ${CMAKE_CURRENT_BINARY_DIR}/cli_checkpoint_adaptive --adaptive)
set_tests_properties(cli.checkpoint_resume_adaptive_same_csv_and_ply PROPERTIES TIMEOUT 240)
