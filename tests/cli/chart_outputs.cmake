# `radiosity chart` writes its CSV files and both PNG charts (gnuplot must be installed).
file(REMOVE_RECURSE ${OUT})
execute_process(COMMAND ${BIN} chart builtin:box --seconds 0.3 --reference-rays 20000
                        --method shooting/reflectance --method gathering/constant:0.6
                        --out ${OUT} --name box
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "chart failed with status ${rc}: ${err}")
endif()
foreach(f box.csv box_efficiency.csv box_error.png box_efficiency.png)
  if(NOT EXISTS ${OUT}/${f})
    message(FATAL_ERROR "chart did not write ${f}")
  endif()
endforeach()
file(READ ${OUT}/box_error.png magic LIMIT 8 HEX)
if(NOT magic STREQUAL "89504e470d0a1a0a")
  message(FATAL_ERROR "box_error.png is not a PNG file")
endif()
if(NOT out MATCHES "\\| shooting/reflectance \\| [0-9]+ \\|")
  message(FATAL_ERROR "no table row: ${out}")
endif()
