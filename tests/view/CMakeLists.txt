# The live view (`radiosity view`) in headless Chromium, against a real server. Skips
# (exit 77) without node, chromium or web/view's node_modules, and fails instead under
# RADIOSITY_REQUIRE_NODE_TOOLS=1 (as .ci/run sets).
find_program(RADIOSITY_NODE node)
# view.browser_adaptive_view: the same with an adaptive solve, whose leaf mesh the page draws
# as it grows (MODE adaptive in view_test.mjs).
foreach(mode patches adaptive)
  set(name view.browser_live_view)
  if(mode STREQUAL adaptive)
    set(name view.browser_adaptive_view)
  endif()
  if(RADIOSITY_NODE)
    add_test(NAME ${name}
      COMMAND ${RADIOSITY_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/view_test.mjs
              $<TARGET_FILE_DIR:radiosity> ${PROJECT_SOURCE_DIR}/web/view
              ${CMAKE_CURRENT_BINARY_DIR}/screenshots/${mode} ${mode})
  else()
    add_test(NAME ${name}
      COMMAND sh -c "echo 'no node on PATH'; test \"$RADIOSITY_REQUIRE_NODE_TOOLS\" != 1 || exit 1; exit 77")
  endif()
  set_tests_properties(${name} PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
endforeach()

# What stops `radiosity view` before it serves: exit status 2 and one line naming it.
set(RADIOSITY_EXPECT_EXIT ${PROJECT_SOURCE_DIR}/tests/cli/expect_exit.cmake)
add_test(NAME view.bad_listen_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=$<TARGET_FILE:radiosity> -DEXPECT_RC=2
          "-DARGS=view;--server;127.0.0.1:1;solve-1;--listen;nowhere"
          "-DEXPECT_ERROR=^radiosity: error: --listen nowhere: expected HOST:PORT"
          -P ${RADIOSITY_EXPECT_EXIT})
add_test(NAME view.missing_page_exit_status
  COMMAND ${CMAKE_COMMAND} -DBIN=$<TARGET_FILE:radiosity> -DEXPECT_RC=2
          "-DARGS=view;--server;127.0.0.1:1;solve-1;--web-root;/no/such/dir"
          "-DEXPECT_ERROR=^radiosity: error: the page's file /no/such/dir/index.html is missing"
          -P ${RADIOSITY_EXPECT_EXIT})
