# One solve over the ranks of an MPI job (server/cluster): script tests that start real
# jobs with the launcher FindMPI found (tests/cluster/mpi_common.sh has the settings
# they need on one host, as root, in a container). Only with RADIOSITY_MPI.
set(RADIOSITY_BIN $<TARGET_FILE:radiosity>)
set(CLUSTER_TEST_ENV "MPIEXEC=${MPIEXEC_EXECUTABLE}")
foreach(name identical refusal killed_rank)
  add_test(NAME cluster.${name}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.sh ${RADIOSITY_BIN})
  set_tests_properties(cluster.${name} PROPERTIES ENVIRONMENT "${CLUSTER_TEST_ENV}"
    LABELS "mpi" TIMEOUT 300)
endforeach()
