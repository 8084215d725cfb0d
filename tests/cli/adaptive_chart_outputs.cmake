# `radiosity charts --adaptive --quick` writes the adaptive elements' measurement: per
# scene its CSV, the chart's data and PNG, and adaptive.md with the tables and the three
# targets' rows (gnuplot must be installed). Quick: coarse references and 0.3 s runs, so
# the figures are not a measurement; only that every file and row is there.
file(REMOVE_RECURSE ${OUT})
execute_process(COMMAND ${BIN} charts --adaptive --quick --out ${OUT}
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "charts --adaptive --quick failed with status ${rc}: ${err}")
endif()
foreach(scene cornell split)
  foreach(f .csv _count.dat _time.dat .gp .png)
    if(NOT EXISTS ${OUT}/adaptive_${scene}${f})
      message(FATAL_ERROR "charts --adaptive did not write adaptive_${scene}${f}")
    endif()
  endforeach()
endforeach()
file(READ ${OUT}/adaptive_cornell.png magic LIMIT 8 HEX)
if(NOT magic STREQUAL "89504e470d0a1a0a")
  message(FATAL_ERROR "adaptive_cornell.png is not a PNG file")
endif()
if(EXISTS ${OUT}/summary.md)
  message(FATAL_ERROR "charts --adaptive wrote summary.md, which is the whole run's")
endif()
file(READ ${OUT}/adaptive.md md)
if(NOT md STREQUAL out)
  message(FATAL_ERROR "adaptive.md is not what was printed")
endif()
foreach(row "\\| adaptive, budget [0-9]+ \\| [0-9]+ \\| [0-9]+ \\|"
            "\\| uniform elements, edge 0\\.1 \\| [0-9]+ \\|"
            "\\| classic --max-edge 0\\.1 \\| 300 \\|"
            "ratio to 4× \\(target ≤ 1\\)"
            "time ratio \\(target ≤ 1\\.2\\)"
            # The over-tessellated box's pair: grouped back into the unsplit box, it
            # ends each batch at the unsplit run's error, digit for digit.
            "\\| 150 \\| [0-9.]+, [0-9.]+ s \\([0-9.]+ s\\), [0-9.e+]+ \\| [^|]+ \\| [^|]+ \\| [^|]+ \\| [^|]+ \\| yes \\|")
  if(NOT md MATCHES "${row}")
    message(FATAL_ERROR "no row matching ${row} in adaptive.md: ${md}")
  endif()
endforeach()
