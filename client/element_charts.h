// File: element_charts.h
// Issue 11's measurement, a step of `radiosity charts`: adaptive elements against uniform
// meshes by the error of the function each displays (engine/displayed_error.h), against
// element count and against wall time, on the Cornell box, its small-light variant and
// its over-tessellated variant (builtin:cornell:split=16), with the three targets
// stated as measured ratios. The curve arithmetic the targets need is here too, apart
// from the runs, so that a test can feed it known curves.
#pragma once

#include <optional>
#include <ostream>
#include <string>
#include <vector>

namespace rad::cli {

// A point of a curve: error y at x (element count, paths or seconds).
struct CurvePoint {
    double x = 0, y = 0;
};

// y at x on the curve through `points` (x increasing), linear in log x and log y between
// neighbours; NaN outside [first x, last x] or where a y is not positive.
double LogLogAt(const std::vector<CurvePoint>& points, double x);

// The x from which the curve stays at or below `level`: interpolated (log-log) between
// its last point above `level` and the next; its first x when none is above; nullopt
// when its last point is above.
std::optional<double> ReachesAt(const std::vector<CurvePoint>& points, double level);

// The first x at which the curve is at or below `level`: interpolated (log-log) between
// the point before and the first point at or below it; its first x when that is the first
// point; nullopt when no point is that low. For two runs that should give the same error
// per path (the over-tessellated box's and the unsplit box's), where a plateau's last
// digits may rise again after the level is met.
std::optional<double> FirstReachesAt(const std::vector<CurvePoint>& points, double level);

struct ElementChartsArgs {
    std::string out = "docs/charts";
    double seconds = 6;  // per run; the over-tessellated scene's runs get twice as long
    // Small meshes, coarse references and short runs: checks that the files are written
    // (the test suite's run), not a measurement.
    bool quick = false;
};

// Runs the measurement, writes adaptive_<scene>.csv, .dat, .gp and .png into a.out and
// appends its section of summary.md (tables and the targets) to `md`; progress on `log`.
void ChartsElements(const ElementChartsArgs& a, std::ostream& md, std::ostream& log);

}  // namespace rad::cli
