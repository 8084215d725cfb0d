set terminal pngcairo size 1300,560 font 'sans,10'
set output 'docs/charts/adaptive_split.png'
set datafile separator ','
set logscale xy
set grid
set multiplot layout 1,2 title 'builtin:cornell:split=16: error of the displayed function against a fine reference' noenhanced
set xlabel 'elements (leaves; patches of a classic solve)'
set ylabel 'relative L2 error of the displayed B'
set key top right
set title 'at 4.87e+07 paths'
plot 'docs/charts/adaptive_split_count.dat' index 0 using 1:2 with linespoints lw 2 pt 7 title 'adaptive', '' index 1 using 1:2 with linespoints lw 2 pt 5 title 'uniform elements (smooth)'
set xlabel 'wall time of the solve (s, 2 threads)'
set title 'against time'
set key outside right font ',8'
plot 'docs/charts/adaptive_split_time.dat' index 0 using 1:2 with lines lw 2 lc rgb '#c00000' title 'adaptive, budget 500' noenhanced, 'docs/charts/adaptive_split_time.dat' index 1 using 1:2 with lines lw 2 lc rgb '#e07000' title 'adaptive, budget 1000' noenhanced, 'docs/charts/adaptive_split_time.dat' index 2 using 1:2 with lines lw 2 lc rgb '#a0a000' title 'adaptive, budget 2000' noenhanced, 'docs/charts/adaptive_split_time.dat' index 3 using 1:2 with lines lw 2 lc rgb '#008000' title 'adaptive, budget 4000' noenhanced, 'docs/charts/adaptive_split_time.dat' index 4 using 1:2 with lines lw 2 lc rgb '#00a0a0' title 'adaptive, budget 8000' noenhanced, 'docs/charts/adaptive_split_time.dat' index 5 using 1:2 with lines lw 1 dt 2 lc rgb '#000060' title 'uniform elements, edge 0.2' noenhanced, 'docs/charts/adaptive_split_time.dat' index 6 using 1:2 with lines lw 1 dt 2 lc rgb '#1c1c9c' title 'uniform elements, edge 0.14' noenhanced, 'docs/charts/adaptive_split_time.dat' index 7 using 1:2 with lines lw 1 dt 2 lc rgb '#3838d0' title 'uniform elements, edge 0.1' noenhanced, 'docs/charts/adaptive_split_time.dat' index 8 using 1:2 with lines lw 1 dt 2 lc rgb '#5a5aff' title 'uniform elements, edge 0.07' noenhanced, 'docs/charts/adaptive_split_time.dat' index 9 using 1:2 with lines lw 1 dt 2 lc rgb '#7a7aff' title 'uniform elements, edge 0.05' noenhanced, 'docs/charts/adaptive_split_time.dat' index 10 using 1:2 with lines lw 1 dt 2 lc rgb '#9898ff' title 'uniform elements, edge 0.035' noenhanced, 'docs/charts/adaptive_split_time.dat' index 11 using 1:2 with lines lw 1 dt 2 lc rgb '#b4b4ff' title 'uniform elements, edge 0.025' noenhanced, 'docs/charts/adaptive_split_time.dat' index 12 using 1:2 with lines lw 1 dt 2 lc rgb '#000000' title 'uniform elements, edge 0.0125' noenhanced
unset multiplot
