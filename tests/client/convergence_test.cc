// The rate of convergence the charts report: the least-squares slope of log(error) on
// log(time), checked on exact power laws, on noise about one, and on what it leaves out.
#include "client/convergence.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace rad::cli {
namespace {

// error = c t^k at times growing 1.3-fold, as a chart's batches do.
std::vector<TimedError> PowerLaw(double c, double k, int n) {
    std::vector<TimedError> points;
    double t = 0.01;
    for (int i = 0; i < n; ++i, t *= 1.3) points.push_back({t, c * std::pow(t, k)});
    return points;
}

TEST(ConvergenceSlope, RecoversAnExactPowerLaw) {
    EXPECT_NEAR(ConvergenceSlope(PowerLaw(0.03, -0.5, 30), 0), -0.5, 1e-12);
    EXPECT_NEAR(ConvergenceSlope(PowerLaw(2.0, -1.0, 30), 0), -1.0, 1e-12);
    EXPECT_NEAR(ConvergenceSlope(PowerLaw(0.1, 0.0, 30), 0), 0.0, 1e-12);
}

TEST(ConvergenceSlope, ASymmetricWobbleLeavesTheSlope) {
    // Alternate factors e and 1/e about an exact t^-0.5 over an even count of points:
    // the fit's residuals, not its slope, take them (to within the lever of the ends).
    std::vector<TimedError> points = PowerLaw(0.05, -0.5, 40);
    for (size_t i = 0; i < points.size(); ++i) points[i].error *= i % 2 ? 1.1 : 1 / 1.1;
    EXPECT_NEAR(ConvergenceSlope(points, 0), -0.5, 0.01);
}

TEST(ConvergenceSlope, LeavesOutTheStart) {
    // A pilot at a flat error, then t^-0.5: the fit after the pilot sees the latter only.
    std::vector<TimedError> points;
    for (double t = 0.01; t < 1; t *= 1.3) points.push_back({t, 0.2});
    for (double t = 1; t < 100; t *= 1.3) points.push_back({t, 0.2 / std::sqrt(t)});
    EXPECT_NEAR(ConvergenceSlope(points, 0.99), -0.5, 1e-12);
    EXPECT_GT(ConvergenceSlope(points, 0), -0.5);
}

TEST(ConvergenceSlope, NeedsThreeUsablePoints) {
    EXPECT_TRUE(std::isnan(ConvergenceSlope({}, 0)));
    EXPECT_TRUE(std::isnan(ConvergenceSlope({{1, 0.1}, {2, 0.05}}, 0)));
    // Points at or before the cut, or with a zero error, do not count.
    EXPECT_TRUE(std::isnan(ConvergenceSlope({{1, 0.1}, {2, 0.05}, {3, 0.04}}, 1)));
    EXPECT_TRUE(std::isnan(ConvergenceSlope({{1, 0.1}, {2, 0}, {3, 0.04}}, 0)));
    // Three points at one time give no slope.
    EXPECT_TRUE(std::isnan(ConvergenceSlope({{2, 0.1}, {2, 0.05}, {2, 0.04}}, 0)));
}

}  // namespace
}  // namespace rad::cli
