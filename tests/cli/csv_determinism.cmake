# The same seed must give the same CSV, byte for byte, on 1, 2 and 3 threads, for both
# estimators.
file(MAKE_DIRECTORY ${OUT})
foreach(est shooting gathering)
  foreach(t 1 2 3)
    execute_process(COMMAND ${BIN} solve builtin:cornell --max-edge 0.15 --estimator ${est}
                            --paths 60000 --seed 7 --threads ${t} --csv ${OUT}/${est}_${t}.csv
                    RESULT_VARIABLE rc OUTPUT_QUIET)
    if(NOT rc EQUAL 0)
      message(FATAL_ERROR "solve failed with status ${rc}")
    endif()
  endforeach()
  foreach(t 2 3)
    file(SHA256 ${OUT}/${est}_1.csv a)
    file(SHA256 ${OUT}/${est}_${t}.csv b)
    if(NOT a STREQUAL b)
      message(FATAL_ERROR "${est}: CSV on ${t} threads differs from 1 thread")
    endif()
  endforeach()
endforeach()
