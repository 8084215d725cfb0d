set terminal pngcairo size 900,500 font 'sans,10'
set output 'docs/charts/stability_reflectance.png'
set datafile separator ','
set grid
set logscale y
set xlabel 'R'
set ylabel 'rays per path; seconds to 1% error'
set title 'closed box, alpha = R: cost grows as 1/(1-R)'
plot 'docs/charts/stability_reflectance.dat' using 1:2 with linespoints lw 2 title 'measured rays/path', '' using 1:3 with lines dt 2 title '1/(1-R)', '' using 1:4 with linespoints title 'seconds to 1%'
