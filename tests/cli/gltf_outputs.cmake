# --gltf and --exr end to end: a solve of the converted Cornell box (glTF in) writes the
# solved mesh and the linear picture, an adaptive solve its leaf mesh; then the Khronos
# glTF validator (tools/gltf/validate.mjs) must find no error in any exported .glb.
# Without node or tools/gltf/node_modules the validation is skipped (the output
# "SKIPPED" is the test's skip marker), unless RADIOSITY_REQUIRE_NODE_TOOLS=1 (CI), where
# missing tools fail the test.
file(MAKE_DIRECTORY ${OUT})
function(run)
  execute_process(COMMAND ${BIN} ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out
                  ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "radiosity ${ARGN} failed with status ${rc}: ${err}")
  endif()
endfunction()
run(solve ${DATA}/CornellBox-Original.glb --paths 100000 --gltf ${OUT}/cornell.glb
    --exr ${OUT}/cornell.exr --png ${OUT}/cornell.png)
run(solve builtin:cornell --adaptive --paths 100000 --gltf ${OUT}/adaptive.glb
    --exr ${OUT}/adaptive.exr)
foreach(f cornell.glb adaptive.glb)
  file(READ ${OUT}/${f} magic LIMIT 4 HEX)
  if(NOT magic STREQUAL "676c5446")  # "glTF"
    message(FATAL_ERROR "${f} is not a binary glTF file")
  endif()
endforeach()
foreach(f cornell.exr adaptive.exr)
  file(READ ${OUT}/${f} magic LIMIT 4 HEX)
  if(NOT magic STREQUAL "762f3101")
    message(FATAL_ERROR "${f} is not an OpenEXR file (magic ${magic})")
  endif()
endforeach()

set(modules ${TOOLS}/node_modules/gltf-validator)
find_program(NODE node)
if(NOT NODE OR NOT EXISTS ${modules})
  set(why "node or ${modules} missing (run 'npm ci' in ${TOOLS})")
  if("$ENV{RADIOSITY_REQUIRE_NODE_TOOLS}" STREQUAL "1")
    message(FATAL_ERROR "RADIOSITY_REQUIRE_NODE_TOOLS=1 but ${why}")
  endif()
  message("SKIPPED: ${why}")
  return()
endif()
execute_process(COMMAND ${NODE} ${TOOLS}/validate.mjs ${OUT}/cornell.glb ${OUT}/adaptive.glb
                RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the glTF validator found errors (status ${rc})")
endif()
