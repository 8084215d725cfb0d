#include "client/convergence.h"

#include <cmath>
#include <limits>

namespace rad::cli {

double ConvergenceSlope(const std::vector<TimedError>& points, double after_seconds) {
    // Centred sums, so that a long run's large log(time) does not cancel digits.
    double n = 0, mx = 0, my = 0;
    for (const TimedError& p : points) {
        if (!(p.seconds > after_seconds) || !(p.seconds > 0) || !(p.error > 0)) continue;
        n += 1;
        mx += std::log(p.seconds);
        my += std::log(p.error);
    }
    const double nan = std::numeric_limits<double>::quiet_NaN();
    if (n < 3) return nan;
    mx /= n;
    my /= n;
    double sxx = 0, sxy = 0;
    for (const TimedError& p : points) {
        if (!(p.seconds > after_seconds) || !(p.seconds > 0) || !(p.error > 0)) continue;
        const double dx = std::log(p.seconds) - mx;
        sxx += dx * dx;
        sxy += dx * (std::log(p.error) - my);
    }
    return sxx > 0 ? sxy / sxx : nan;
}

}  // namespace rad::cli
