# One solve over several processes. path_share_test: the engine's hook (walk.h,
# PathShare) with threads for ranks, no MPI; it runs in every build. With RADIOSITY_MPI,
# script tests that start real jobs with the launcher FindMPI found
# (tests/cluster/mpi_common.sh has the settings they need on one host, as root, in a
# container), labelled mpi.
add_executable(path_share_test path_share_test.cc)
target_include_directories(path_share_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/engine)
target_link_libraries(path_share_test PRIVATE radiosity_engine GTest::gtest_main radiosity_warnings)
gtest_discover_tests(path_share_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

if(RADIOSITY_MPI)
  # The exchange buffers' allocator; no MPI call, so no launcher.
  add_executable(buffer_test buffer_test.cc)
  target_link_libraries(buffer_test PRIVATE radiosity_cluster GTest::gtest_main radiosity_warnings)
  gtest_discover_tests(buffer_test DISCOVERY_TIMEOUT 60)
  # The packing cost of the communication model at 64 owners (README.md), in one process;
  # the quick run checks every owner's buffer against the parts.
  add_executable(pack_bench pack_bench.cc)
  target_include_directories(pack_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/engine)
  target_link_libraries(pack_bench PRIVATE radiosity_cluster radiosity_warnings)
  add_test(NAME cluster.pack_bench_quick COMMAND pack_bench --quick)
  set_tests_properties(cluster.pack_bench_quick PROPERTIES
    PASS_REGULAR_EXPRESSION "pack_bench: 2 ranks, 94,224 patches, .* for 2 owners: .* ns an entry")
  set(RADIOSITY_BIN $<TARGET_FILE:radiosity>)
  set(CLUSTER_TEST_ENV "MPIEXEC=${MPIEXEC_EXECUTABLE}")
  # Under a sanitizer cluster.identical plays 2 and 3 ranks (an even and an uneven deal
  # of the chunks): its 16 jobs at 1-4 ranks took 18.5 s of the clean-clone ASan suite.
  # In Release 8 ranks too (issue 14 asks for 4 and 8 oversubscribed): 5 s more.
  set(identical_ranks 1 2 3 4 8)
  if(RADIOSITY_SANITIZE)
    set(identical_ranks 2 3)
  endif()
  foreach(name identical refusal killed_rank checkpoint leak_check)
    set(extra)
    if(name STREQUAL identical)
      set(extra ${identical_ranks})
    endif()
    add_test(NAME cluster.${name}
      COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.sh ${RADIOSITY_BIN} ${extra})
    set_tests_properties(cluster.${name} PROPERTIES ENVIRONMENT "${CLUSTER_TEST_ENV}"
      LABELS "mpi" TIMEOUT 300)
  endforeach()
  # The service under mpirun -n 2 against one process, through the Python client (exit
  # 77, skipped, without it, unless RADIOSITY_REQUIRE_PYTHON=1).
  add_test(NAME cluster.service
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/service_test.sh $<TARGET_FILE:radiosity-server>
            ${RADIOSITY_BIN} ${CMAKE_BINARY_DIR}/python)
  set_tests_properties(cluster.service PROPERTIES ENVIRONMENT "${CLUSTER_TEST_ENV}"
    LABELS "mpi" TIMEOUT 300 SKIP_RETURN_CODE 77)
endif()
