set terminal pngcairo size 900,500 font 'sans,10'
set output 'docs/charts/stability_tiny_light.png'
set datafile separator ','
set grid
set logscale xy
set xlabel 'light size S (side, relative to the published light)'
set ylabel 'relative RMS error of B'
set title 'Cornell box, equal time: gathering fails as the light shrinks, unless it samples the light'
plot 'docs/charts/stability_tiny_light.dat' using 1:2 with linespoints lw 2 title 'shooting', '' using 1:3 with linespoints lw 2 title 'gathering', '' using 1:4 with linespoints lw 2 title 'gathering with light sampling'
