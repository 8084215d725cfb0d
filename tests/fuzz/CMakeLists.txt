# libFuzzer harnesses, one per input format (README.md, "Fuzzing and sanitizers"). With
# RADIOSITY_FUZZ (clang) each NAME_fuzz is a libFuzzer binary; otherwise it is linked with
# replay_main.cc instead. Either way ctest replays the seed corpus (corpus/NAME) and every
# committed finding (crashes/NAME) through the harness once: fuzz.NAME.replay.
function(radiosity_fuzzer name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  add_executable(${name}_fuzz ${name}_fuzz.cc)
  target_link_libraries(${name}_fuzz PRIVATE ${ARG_LIBS} radiosity_warnings)
  set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/crashes/${name})
    list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/crashes/${name})
  endif()
  if(RADIOSITY_FUZZ)
    target_link_options(${name}_fuzz PRIVATE -fsanitize=fuzzer)
    # -runs=0: run the given inputs once and stop, fuzzing nothing.
    add_test(NAME fuzz.${name}.replay COMMAND ${name}_fuzz -runs=0 ${inputs})
  else()
    target_sources(${name}_fuzz PRIVATE replay_main.cc)
    add_test(NAME fuzz.${name}.replay COMMAND ${name}_fuzz ${inputs})
  endif()
  set_tests_properties(fuzz.${name}.replay PROPERTIES TIMEOUT 120 LABELS fuzz)
endfunction()

radiosity_fuzzer(obj_loader LIBS radiosity_engine)
radiosity_fuzzer(policy LIBS radiosity_engine)
radiosity_fuzzer(region LIBS radiosity_engine)
radiosity_fuzzer(ply LIBS radiosity_engine)
radiosity_fuzzer(csv LIBS radiosity_engine)
radiosity_fuzzer(cli LIBS radiosity_cli)
radiosity_fuzzer(gltf LIBS radiosity_engine)
radiosity_fuzzer(service LIBS radiosity_service spdlog::spdlog)
