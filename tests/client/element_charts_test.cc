// The curve arithmetic of the adaptive elements' chart (client/element_charts.h): error
// at an element count or a time between measured points, and the time from which a run
// stays below an error, checked on exact power laws and on curves that wander.
#include "client/element_charts.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace rad::cli {
namespace {

// y = c x^k at x growing 1.3-fold.
std::vector<CurvePoint> PowerLaw(double c, double k, int n) {
    std::vector<CurvePoint> points;
    double x = 0.01;
    for (int i = 0; i < n; ++i, x *= 1.3) points.push_back({x, c * std::pow(x, k)});
    return points;
}

TEST(LogLogAt, ExactBetweenPointsOfAPowerLaw) {
    const auto curve = PowerLaw(0.03, -0.5, 20);
    for (double x : {0.01, 0.0123, 0.05, 0.3, curve.back().x}) {
        EXPECT_NEAR(LogLogAt(curve, x), 0.03 * std::pow(x, -0.5),
                    1e-12 * 0.03 / std::sqrt(x))
            << x;
    }
}

TEST(LogLogAt, NanOutsideTheCurve) {
    const auto curve = PowerLaw(1, -1, 5);
    EXPECT_TRUE(std::isnan(LogLogAt(curve, 0.009)));
    EXPECT_TRUE(std::isnan(LogLogAt(curve, curve.back().x * 1.01)));
    EXPECT_TRUE(std::isnan(LogLogAt({}, 1)));
    EXPECT_TRUE(std::isnan(LogLogAt({{1, 0.5}, {2, 0}}, 1.5)));  // no log of 0
}

TEST(ReachesAt, InterpolatesTheCrossingOfAFallingCurve) {
    const auto curve = PowerLaw(0.03, -0.5, 20);
    // 0.03 x^-0.5 = 0.1 at x = 0.09.
    ASSERT_TRUE(ReachesAt(curve, 0.1).has_value());
    EXPECT_NEAR(*ReachesAt(curve, 0.1), 0.09, 1e-12);
    EXPECT_EQ(*ReachesAt(curve, 1.0), 0.01);            // below from the start
    EXPECT_FALSE(ReachesAt(curve, 0.001).has_value());  // never that low
}

TEST(ReachesAt, CountsOnlyTheLastCrossing) {
    // Below 0.5 at x = 2, above again at 3, below for good from between 3 and 4.
    const std::vector<CurvePoint> curve = {
        {1, 1}, {2, 0.4}, {3, 0.8}, {4, 0.2}, {5, 0.1}};
    const double at = *ReachesAt(curve, 0.5);
    EXPECT_GT(at, 3);
    EXPECT_LT(at, 4);
    // log-log between (3, 0.8) and (4, 0.2).
    EXPECT_NEAR(
        at,
        std::exp(std::log(3) + std::log(0.8 / 0.5) / std::log(4.0) * std::log(4.0 / 3)),
        1e-12);
    EXPECT_FALSE(ReachesAt({{1, 0.1}, {2, 0.6}}, 0.5).has_value());
}

TEST(FirstReachesAt, TakesTheFirstCrossingEvenIfTheCurveRisesAgain) {
    // Below 0.5 first between x = 1 and 2, above again at 3.
    const std::vector<CurvePoint> curve = {
        {1, 1}, {2, 0.4}, {3, 0.8}, {4, 0.2}, {5, 0.1}};
    ASSERT_TRUE(FirstReachesAt(curve, 0.5).has_value());
    // log-log between (1, 1) and (2, 0.4).
    EXPECT_NEAR(*FirstReachesAt(curve, 0.5),
                std::exp(std::log(2.0) / std::log(2.5) * std::log(2.0)), 1e-12);
    EXPECT_EQ(*FirstReachesAt(curve, 0.4), 2);  // met at a point: that point's x
    EXPECT_EQ(*FirstReachesAt(curve, 2.0), 1);  // below from the start
    EXPECT_FALSE(FirstReachesAt(curve, 0.05).has_value());
    EXPECT_FALSE(FirstReachesAt({}, 1).has_value());
}

}  // namespace
}  // namespace rad::cli
