# Runs BIN with ARGS and checks its exit status is EXPECT_RC and that stderr is exactly one
# line starting with "radiosity: error:".
execute_process(COMMAND ${BIN} ${ARGS} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL EXPECT_RC)
  message(FATAL_ERROR "exit status ${rc}, expected ${EXPECT_RC}; stderr: ${err}")
endif()
string(REGEX MATCHALL "\n" newlines "${err}")
list(LENGTH newlines lines)
if(NOT lines EQUAL 1 OR NOT err MATCHES "^radiosity: error: ")
  message(FATAL_ERROR "expected one error line, got: ${err}")
endif()
message(STATUS "ok: ${err}")
