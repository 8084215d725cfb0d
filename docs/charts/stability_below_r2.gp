set terminal pngcairo size 900,500 font 'sans,10'
set output 'docs/charts/stability_below_r2.png'
set datafile separator ','
set grid
set logscale x
set xlabel 'paths'
set ylabel 'patch 0: B and reported standard error'
set title 'furnace (B = 2): alpha = R (stable) and alpha = 0.2 < R^2 (no variance)'
plot 'docs/charts/stability_below_r2.dat' index 0 using 2:3 with lines lw 2 title 'B, alpha = R', '' index 0 using 2:4 with lines title 'reported SE, alpha = R', '' index 1 using 2:3 with lines lw 2 title 'B, alpha = 0.2', '' index 1 using 2:4 with lines title 'reported SE, alpha = 0.2', 2 with lines dt 2 lc 0 title 'exact B'
