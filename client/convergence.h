// File: convergence.h
// The rate of convergence of a chart's run: how fast its error falls with wall time, as
// the least-squares slope of log(error) against log(time). Independent Monte Carlo paths
// give error ~ time^(-1/2), so a slope near -0.5; a steeper one means the error falls
// faster than that (as quasi-random points can), a flatter one a bias or a floor.
// Apart from the chart's command so that a test can feed it exact power laws.
#pragma once

#include <vector>

namespace rad::cli {

struct TimedError {
    double seconds = 0;  // wall time since the run's start
    double error = 0;    // its error at that time
};

// The slope of log(error) on log(seconds), fitted by least squares over the points with
// seconds > after_seconds (and both values positive); NaN when fewer than three points
// remain or they all share one time.
double ConvergenceSlope(const std::vector<TimedError>& points, double after_seconds);

}  // namespace rad::cli
