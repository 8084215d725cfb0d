# Runs BIN with ARGS and checks its exit status is EXPECT_RC and that stderr is exactly one
# line starting with "radiosity: error:". With EXPECT_ERROR (a regular expression), that
# line must also match it, so that a test sees the error it is about and not another one.
execute_process(COMMAND ${BIN} ${ARGS} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL EXPECT_RC)
  message(FATAL_ERROR "exit status ${rc}, expected ${EXPECT_RC}; stderr: ${err}")
endif()
string(REGEX MATCHALL "\n" newlines "${err}")
list(LENGTH newlines lines)
if(NOT lines EQUAL 1 OR NOT err MATCHES "^radiosity: error: ")
  message(FATAL_ERROR "expected one error line, got: ${err}")
endif()
if(DEFINED EXPECT_ERROR AND NOT err MATCHES "${EXPECT_ERROR}")
  message(FATAL_ERROR "the error line does not match '${EXPECT_ERROR}': ${err}")
endif()
message(STATUS "ok: ${err}")
