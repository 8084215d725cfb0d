set terminal pngcairo size 900,600 font 'sans,10'
set output 'docs/charts/figure3.png'
set datafile separator ','
set samples 500
set xrange [0:1]
set logscale y
set grid
set xlabel 'alpha (constant survival probability)'
set ylabel 'inverse efficiency (variance x cost), normalised'
set title 'Figure 3: measured (points; hollow where the variance estimate is unreliable) and [1/(1-R^2/alpha)][1/(1-alpha)] (lines)'
plot 'docs/charts/figure3_0.3.dat' using 1:($4==1?$2:1/0) with points pt 7 lc 1 title 'R = 0.3', 'docs/charts/figure3_0.3.dat' using 1:($4==0?$2:1/0) with points pt 6 lc 1 notitle, [0.0918:0.97] (1/(1-0.09/x)/(1-x))/2.04082 with lines lc 1 notitle, 'docs/charts/figure3_0.5.dat' using 1:($4==1?$2:1/0) with points pt 7 lc 2 title 'R = 0.5', 'docs/charts/figure3_0.5.dat' using 1:($4==0?$2:1/0) with points pt 6 lc 2 notitle, [0.255:0.97] (1/(1-0.25/x)/(1-x))/4 with lines lc 2 notitle, 'docs/charts/figure3_0.8.dat' using 1:($4==1?$2:1/0) with points pt 7 lc 3 title 'R = 0.8', 'docs/charts/figure3_0.8.dat' using 1:($4==0?$2:1/0) with points pt 6 lc 3 notitle, [0.6528:0.97] (1/(1-0.64/x)/(1-x))/25 with lines lc 3 notitle
