set terminal pngcairo size 1200,650 font 'sans,10'
set linetype 9 lc rgb '#8b4513'
set linetype 10 lc rgb '#ff69b4'
set linetype 11 lc rgb '#808080'
set linetype 12 lc rgb '#6b8e23'
set output 'docs/charts/cornell_error.png'
set datafile separator ','
set logscale xy
set grid
set key outside right
set xlabel 'wall time (s, 2 threads)'
set ylabel 'area-weighted relative RMS error of B'
set title 'builtin:cornell, 1093 patches: error against the reference (solid), reported (dotted)'
plot 'docs/charts/cornell_shooting_reflectance.dat' using 1:2 with lines lw 2 lc 1 title 'shooting/reflectance, slope -0.51' noenhanced, 'docs/charts/cornell_shooting_reflectance.dat' using 1:3 with lines dt 3 lc 1 notitle, 'docs/charts/cornell_shooting_random_reflectance.dat' using 1:2 with lines lw 2 lc 2 title 'shooting-random/reflectance, slope -0.50' noenhanced, 'docs/charts/cornell_shooting_random_reflectance.dat' using 1:3 with lines dt 3 lc 2 notitle, 'docs/charts/cornell_shooting_constant_0_5.dat' using 1:2 with lines lw 2 lc 3 title 'shooting/constant:0.5 (flagged), slope -0.51' noenhanced, 'docs/charts/cornell_shooting_constant_0_5.dat' using 1:3 with lines dt 3 lc 3 notitle, 'docs/charts/cornell_shooting_constant_0_9.dat' using 1:2 with lines lw 2 lc 4 title 'shooting/constant:0.9, slope -0.51' noenhanced, 'docs/charts/cornell_shooting_constant_0_9.dat' using 1:3 with lines dt 3 lc 4 notitle, 'docs/charts/cornell_shooting_infinite_4.dat' using 1:2 with lines lw 2 lc 5 title 'shooting/infinite:4, slope -0.00' noenhanced, 'docs/charts/cornell_shooting_infinite_4.dat' using 1:3 with lines dt 3 lc 5 notitle, 'docs/charts/cornell_shooting_infinite_12.dat' using 1:2 with lines lw 2 lc 6 title 'shooting/infinite:12, slope -0.47' noenhanced, 'docs/charts/cornell_shooting_infinite_12.dat' using 1:3 with lines dt 3 lc 6 notitle, 'docs/charts/cornell_gathering_reflectance.dat' using 1:2 with lines lw 2 lc 7 title 'gathering/reflectance, slope -0.50' noenhanced, 'docs/charts/cornell_gathering_reflectance.dat' using 1:3 with lines dt 3 lc 7 notitle, 'docs/charts/cornell_gathering_area_reflectance.dat' using 1:2 with lines lw 2 lc 8 title 'gathering-area/reflectance, slope -0.51' noenhanced, 'docs/charts/cornell_gathering_area_reflectance.dat' using 1:3 with lines dt 3 lc 8 notitle, 'docs/charts/cornell_gathering_light_reflectance.dat' using 1:2 with lines lw 2 lc 9 title 'gathering-light/reflectance, slope -0.49' noenhanced, 'docs/charts/cornell_gathering_light_reflectance.dat' using 1:3 with lines dt 3 lc 9 notitle, 'docs/charts/cornell_gathering_radiosity_driven__after_20__shooting_.dat' using 1:2 with lines lw 2 lc 10 title 'gathering/radiosity-driven (after 20% shooting), slope -0.00' noenhanced, 'docs/charts/cornell_gathering_radiosity_driven__after_20__shooting_.dat' using 1:3 with lines dt 3 lc 10 notitle
set output 'docs/charts/cornell_efficiency.png'
unset logscale
set logscale y
set style fill solid 0.6
set boxwidth 0.7
set key off
set xtics rotate by -30 noenhanced
set ylabel 'efficiency 1/(error^2 x time)'
set xlabel ''
set title 'builtin:cornell: efficiency per method'
plot 'docs/charts/cornell_efficiency.csv' every ::1 using 0:2:xtic(1) with boxes lc 3
