#include "client/element_charts.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>

#include "client/chart_util.h"
#include "client/console.h"
#include "engine/displayed_error.h"
#include "engine/elements.h"
#include "engine/error.h"
#include "engine/linear_solve.h"
#include "engine/obj_loader.h"
#include "engine/progressive_solve.h"
#include "engine/ray_caster.h"
#include "engine/scene_analysis.h"
#include "engine/scene_grouping.h"
#include "engine/sparse_form_factors.h"

namespace rad::cli {

double LogLogAt(const std::vector<CurvePoint>& points, double x) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    if (points.empty() || !(x >= points.front().x) || !(x <= points.back().x)) return nan;
    for (size_t k = 0; k + 1 < points.size(); ++k) {
        const CurvePoint& a = points[k];
        const CurvePoint& b = points[k + 1];
        if (x > b.x) continue;
        if (!(a.y > 0) || !(b.y > 0) || !(a.x > 0)) return nan;
        if (b.x <= a.x) return a.y;
        const double w = std::log(x / a.x) / std::log(b.x / a.x);
        return std::exp(std::log(a.y) + w * std::log(b.y / a.y));
    }
    return points.back().y > 0 ? points.back().y : nan;
}

namespace {

// Where the curve crosses `level` between a (above it) and b (at or below it), log-log;
// b's x where that is undefined.
double CrossingAt(const CurvePoint& a, const CurvePoint& b, double level) {
    if (!(a.x > 0) || !(b.y > 0) || b.y >= a.y) return b.x;
    const double w = std::log(a.y / level) / std::log(a.y / b.y);
    return std::exp(std::log(a.x) + w * std::log(b.x / a.x));
}

}  // namespace

std::optional<double> ReachesAt(const std::vector<CurvePoint>& points, double level) {
    if (points.empty() || points.back().y > level) return std::nullopt;
    size_t above = points.size();
    for (size_t k = 0; k < points.size(); ++k) {
        if (points[k].y > level) above = k;
    }
    if (above == points.size()) return points.front().x;
    return CrossingAt(points[above], points[above + 1], level);
}

std::optional<double> FirstReachesAt(const std::vector<CurvePoint>& points,
                                     double level) {
    for (size_t k = 0; k < points.size(); ++k) {
        if (!(points[k].y <= level)) continue;
        if (k == 0) return points[0].x;
        return CrossingAt(points[k - 1], points[k], level);
    }
    return std::nullopt;
}

namespace {

using Clock = std::chrono::steady_clock;
// How large the measurement is.
struct Sizes {
    double reference_edge;        // the reference's uniform mesh (scene units)
    uint32_t reference_rays;      // rays per patch of each of its two seeds
    uint32_t points_per_side;     // n^2 sample points per reference triangle
    double initial_edge;          // adaptive: the top cells' edge
    std::vector<size_t> budgets;  // adaptive: element budgets
    std::vector<double> edges;    // uniform element meshes
    std::vector<double> classic;  // classic solves' --max-edge
    uint64_t first_batch;         // paths; batches grow 1.3-fold
};

// The full run (docs/charts): the reference at 0.0175 m (7,816 patches on the Cornell
// box), 4 points per reference triangle (about 62,000 points), element budgets from 500
// to 8,000, uniform meshes from 0.2 m (about 75 elements) to 0.0125 m (about 13,000, so
// that a budget of 4,000 has a uniform mesh of 4x its elements; the finest is finer than
// the reference, so its error is measured only to the reference's resolution), and
// classic solves down to 0.025 m (a classic solve on the reference's own mesh would
// measure the reference against itself).
Sizes FullSizes() {
    return {0.0175,
            8000,
            2,
            0.1,
            {500, 1000, 2000, 4000, 8000},
            {0.2, 0.14, 0.1, 0.07, 0.05, 0.035, 0.025, 0.0125},
            {0.2, 0.14, 0.1, 0.07, 0.05, 0.035, 0.025},
            65536};
}
Sizes QuickSizes() { return {0.1, 2000, 1, 0.2, {150}, {0.2, 0.1}, {0.2, 0.1}, 8192}; }

struct ChartScene {
    std::string name;  // files: adaptive_<name>.*
    std::string spec;
    std::string surfaces;  // the scene whose fine uniform mesh is the reference
    double seconds_factor = 1;
    bool classic = true;  // also classic solves on its --max-edge meshes
};

std::vector<ChartScene> Scenes(bool quick) {
    if (quick) {
        return {{"cornell", "builtin:cornell", "builtin:cornell", 1, true},
                {"split", "builtin:cornell:split=2", "builtin:cornell", 1, false}};
    }
    // The over-tessellated box's runs get twice the time, so that they can reach the
    // error the unsplit box's runs end at even when they are slower.
    return {{"cornell", "builtin:cornell", "builtin:cornell", 1, true},
            {"small_light", "builtin:cornell:light=0.25", "builtin:cornell:light=0.25", 1,
             true},
            {"split", "builtin:cornell:split=16", "builtin:cornell", 2, false}};
}

// The reference: the mean of two `radiosity reference` solutions (seeds 0x5eed and
// 0x5eee) on the fine uniform mesh, the sample points on that mesh, and the reference's
// own relative L2 error estimated from the two (half their difference).
struct FineReference {
    explicit FineReference(Scene s) : scene(std::move(s)) {}
    Scene scene;
    SurfaceSamples samples;
    SampledReference reference;
    uint32_t rays_per_patch = 0;
    double own_error = 0;
    double seconds = 0;
};

std::unique_ptr<FineReference> MakeFineReference(const std::string& spec,
                                                 const Sizes& z) {
    const auto t0 = Clock::now();
    BuildOptions build;
    build.max_edge = z.reference_edge;
    auto r = std::make_unique<FineReference>(LoadScene(spec, build));
    const auto caster = MakeEmbreeRayCaster(r->scene);
    std::vector<std::vector<RgbD>> b;
    for (uint64_t seed : {0x5eedull, 0x5eeeull}) {
        FormFactorOptions o;
        o.rays_per_patch = z.reference_rays;
        o.seed = seed;
        b.push_back(SolveReference(r->scene, EstimateFormFactors(r->scene, *caster, o))
                        .radiosity);
    }
    r->rays_per_patch = z.reference_rays;
    std::vector<RgbD> mean(r->scene.num_patches());
    double num = 0, den = 0;
    for (size_t p = 0; p < mean.size(); ++p) mean[p] = (b[0][p] + b[1][p]) * 0.5;
    for (uint32_t p : NonEmittingPatches(r->scene)) {
        const RgbD d = b[0][p] - b[1][p];
        // Each seed's squared error is half the expected squared difference, their mean's
        // a quarter.
        num += r->scene.area(p) * (d * d).Sum() / 4;
        den += r->scene.area(p) * (mean[p] * mean[p]).Sum();
    }
    r->own_error = den > 0 ? std::sqrt(num / den) : 0;
    r->samples = SampleSurfaces(r->scene, z.points_per_side);
    r->reference = SampleReference(r->scene, r->samples, std::move(mean));
    r->seconds = Seconds(t0);
    return r;
}

struct RunSample {
    double seconds = 0;  // running time of the solve's batches (measuring not counted)
    uint64_t paths = 0;
    size_t elements = 0;  // leaves, or patches of a classic solve
    double error = 0, pointwise = 0, reported = 0;
};

struct Run {
    std::string series;    // "adaptive", "uniform" or "classic"
    double parameter = 0;  // the element budget, or the edge in metres
    std::vector<RunSample> samples;
    // Loading and grouping its input, its ray caster and its scene analysis, for the runs
    // that timed them (the over-tessellated box's pairs); 0 for the others.
    double prep_seconds = 0;
    std::string Label() const {
        if (series == "adaptive") return "adaptive, budget " + Fmt("%.0f", parameter);
        if (series == "uniform") return "uniform elements, edge " + Fmt("%g", parameter);
        return "classic --max-edge " + Fmt("%g", parameter);
    }
    // Error (the projected measure, or the pointwise one) against paths or seconds.
    std::vector<CurvePoint> Curve(bool by_paths, bool pointwise = false) const {
        std::vector<CurvePoint> c;
        for (const RunSample& s : samples) {
            c.push_back({by_paths ? double(s.paths) : s.seconds,
                         pointwise ? s.pointwise : s.error});
        }
        return c;
    }
};

// A scene as the solves see it, with the reference's points located on it.
// `prep_seconds`: from `started` (by default the constructor's start) until its ray
// caster and analysis are made, before the points are located (measuring, not solving).
struct Solvable {
    Scene scene;
    std::unique_ptr<RayCaster> caster;
    std::unique_ptr<SceneAnalysis> analysis;
    std::vector<uint32_t> located;
    double prep_seconds = 0;
    Solvable(Scene s, const FineReference& ref, Clock::time_point started = Clock::now())
        : scene(std::move(s)) {
        caster = MakeEmbreeRayCaster(scene);
        analysis = std::make_unique<SceneAnalysis>(scene, *caster);
        prep_seconds = Seconds(started);
        located = LocateSamples(ref.samples, ref.scene, scene, *caster);
    }
};

// `spec` loaded and grouped as `solve --adaptive` does, timed from the start (loading).
std::unique_ptr<Solvable> LoadGrouped(const std::string& spec, const FineReference& ref) {
    const auto t0 = Clock::now();
    Grouping grouping = GroupCoplanarPatches(LoadScene(spec, {}));
    return std::make_unique<Solvable>(std::move(grouping.scene), ref, t0);
}

// Plays one solve for `seconds` of running time in batches growing 1.3-fold from
// z.first_batch paths, measuring the displayed function after each.
Run Play(const Solvable& s, const FineReference& ref, SolveOptions o, double seconds,
         const Sizes& z, const std::string& series, double parameter) {
    Run run;
    run.series = series;
    run.parameter = parameter;
    o.walk.seed = 1;
    o.stopping.max_seconds = seconds;
    o.batch_paths = z.first_batch;
    o.batch_growth = 1.3;
    ProgressiveSolve solve(s.scene, *s.caster, *s.analysis, o);
    // The variance check's rays would share the cores with the walks while the clock
    // runs.
    solve.WaitForVerdicts();
    double t = 0;
    while (solve.StopReason(t).empty()) {
        const auto t0 = Clock::now();
        solve.RunBatch({}, t);
        t += Seconds(t0);
        std::vector<RgbD> shown;
        size_t elements = 0;
        if (const ElementMesh* mesh = solve.elements()) {
            shown = SmoothAtSamples(*mesh, mesh->Smooth(solve.ElementResults()),
                                    ref.samples, s.located);
            elements = mesh->num_leaves();
        } else {
            shown = FlatAtSamples(solve.Results(), s.located);
            elements = s.scene.num_patches();
        }
        const DisplayedError e =
            MeasureDisplayedError(ref.scene, ref.samples, shown, ref.reference);
        run.samples.push_back({t, solve.paths_done(), elements, e.projected, e.pointwise,
                               solve.RelativeError()});
    }
    return run;
}

SolveOptions ElementOptions(double initial_edge, size_t budget, bool refine) {
    SolveOptions o;
    o.walk.estimator = Estimator::kShooting;
    o.walk.transition = Transition::kContinuous;
    o.adaptive.enabled = true;
    o.adaptive.initial_edge = initial_edge;
    o.adaptive.max_elements = budget;
    // A uniform mesh: the same elements, scoring and smooth picture, with the first
    // refinement pass beyond any path count a run reaches.
    if (!refine) o.adaptive.first_pass_paths = kBlockPaths << 40;
    return o;
}

// A run's error and elements at `paths` (interpolated in log-log between its samples;
// the elements of the last sample at or before it).
struct AtPaths {
    double error = 0;
    size_t elements = 0;
};
AtPaths At(const Run& r, double paths, bool pointwise = false) {
    AtPaths a{LogLogAt(r.Curve(true, pointwise), paths), r.samples.front().elements};
    for (const RunSample& s : r.samples) {
        if (double(s.paths) <= paths) a.elements = s.elements;
    }
    return a;
}

// "0.83", or "—" for no value (a NaN: out of the measured range, or not reached).
std::string Ratio(double v) { return std::isfinite(v) ? Fmt("%.2f", v) : "—"; }
// "0.0123", or "—" as Ratio.
std::string Value(double v) { return std::isfinite(v) ? Fmt("%.3g", v) : "—"; }

struct SceneRuns {
    ChartScene scene;
    size_t input_patches = 0, grouped_patches = 0;
    std::vector<Run> runs;
    double common_paths = 0;  // the smallest final path count of its element runs
    // The over-tessellated box's third target: per budget, a run on the unsplit box
    // (`scene.surfaces`) and then the split box's own adaptive run (its index in `runs`),
    // each from its input loaded and grouped afresh and timed.
    std::vector<std::pair<Run, size_t>> pairs;
};

void WriteFiles(const ElementChartsArgs& a, const SceneRuns& sr) {
    namespace fs = std::filesystem;
    const fs::path base = fs::path(a.out) / ("adaptive_" + sr.scene.name);
    {
        std::ofstream csv(base.string() + ".csv");
        csv << "series,parameter,seconds,paths,elements,error,pointwise_error,"
               "reported_error\n";
        for (const Run& r : sr.runs) {
            for (const RunSample& s : r.samples) {
                csv << r.series << ',' << r.parameter << ',' << s.seconds << ','
                    << s.paths << ',' << s.elements << ',' << s.error << ','
                    << s.pointwise << ',' << s.reported << '\n';
            }
        }
    }
    // Count panel: one block per series, at the common path count; time panel: one block
    // per run.
    const std::vector<std::string> series = {"adaptive", "uniform", "classic"};
    {
        std::ofstream dat(base.string() + "_count.dat");
        for (const std::string& name : series) {
            dat << "# " << name << "\n";
            for (const Run& r : sr.runs) {
                if (r.series != name) continue;
                const AtPaths p = At(r, sr.common_paths);
                if (std::isfinite(p.error)) dat << p.elements << ',' << p.error << '\n';
            }
            dat << "\n\n";
        }
        std::ofstream time(base.string() + "_time.dat");
        for (const Run& r : sr.runs) {
            time << "# " << r.Label() << "\n";
            for (const RunSample& s : r.samples)
                time << s.seconds << ',' << s.error << '\n';
            time << "\n\n";
        }
    }
    std::ofstream gp(base.string() + ".gp");
    gp << "set terminal pngcairo size 1300,560 font 'sans,10'\nset output '"
       << base.string()
       << ".png'\nset datafile separator ','\nset logscale xy\nset grid\n"
       << "set multiplot layout 1,2 title '" << sr.scene.spec
       << ": error of the displayed function against a fine reference' noenhanced\n"
       << "set xlabel 'elements (leaves; patches of a classic solve)'\n"
       << "set ylabel 'relative L2 error of the displayed B'\nset key top right\n"
       << "set title 'at " << Fmt("%.3g", sr.common_paths) << " paths'\nplot '"
       << base.string() << "_count.dat' index 0 using 1:2 with linespoints lw 2 pt 7 "
       << "title 'adaptive', '' index 1 using 1:2 with linespoints lw 2 pt 5 title "
       << "'uniform elements (smooth)'";
    if (sr.scene.classic) {
        gp << ", '' index 2 using 1:2 with linespoints lw 1 dt 2 pt 4 title 'classic "
              "--max-edge (flat)'";
    }
    gp << "\nset xlabel 'wall time of the solve (s, 2 threads)'\nset title 'against "
          "time'\nset key outside right font ',8'\nplot ";
    int k = 0, adaptive_colour = 1, uniform_colour = 1;
    for (const Run& r : sr.runs) {
        gp << (k ? ", " : "") << "'" << base.string() << "_time.dat' index " << k
           << " using 1:2 with lines ";
        if (r.series == "adaptive") {
            static const std::vector<std::string> warm = {
                "#c00000", "#e07000", "#a0a000", "#008000", "#00a0a0", "#a000a0"};
            gp << "lw 2 lc rgb '" << warm[(adaptive_colour++ - 1) % warm.size()] << "'";
        } else if (r.series == "uniform") {
            static const std::vector<std::string> blues = {
                "#000060", "#1c1c9c", "#3838d0", "#5a5aff", "#7a7aff",
                "#9898ff", "#b4b4ff", "#000000", "#606060"};
            gp << "lw 1 dt 2 lc rgb '" << blues[(uniform_colour++ - 1) % blues.size()]
               << "'";
        } else {
            gp << "lw 1 dt 3 lc rgb '#909090'";
        }
        gp << " title '" << r.Label() << "' noenhanced";
        ++k;
    }
    gp << "\nunset multiplot\n";
    gp.close();
    RunGnuplot(base.string() + ".gp");
}

void Summarize(const SceneRuns& sr, std::ostream& md) {
    md << "\n#### " << sr.scene.spec << " (" << sr.input_patches << " input faces, "
       << sr.grouped_patches << " after grouping)\n\n"
       << "| mesh | elements | paths | seconds | error | pointwise | reported | error at "
       << Fmt("%.3g", sr.common_paths) << " paths |\n"
       << "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n";
    for (const Run& r : sr.runs) {
        const RunSample& s = r.samples.back();
        md << "| " << r.Label() << " | " << s.elements << " | " << s.paths << " | "
           << Fmt("%.2f", s.seconds) << " | " << Fmt("%.3g", s.error) << " | "
           << Fmt("%.3g", s.pointwise) << " | " << Fmt("%.3g", s.reported) << " | "
           << (r.series == "classic" ? "—" : Value(At(r, sr.common_paths).error))
           << " |\n";
    }
}

// The first target on one scene, by one measure: at equal element count, the
// adaptive run against uniform meshes of the same and of 4x its elements, all at the
// scene's common path count.
struct CountRatios {
    size_t elements = 0;
    double error = 0, same = 0, four = 0;  // adaptive; uniform at 1x and 4x its elements
};
CountRatios AtEqualCount(const SceneRuns& sr, const Run& r, bool pointwise) {
    std::vector<CurvePoint> uniform;
    for (const Run& u : sr.runs) {
        if (u.series != "uniform") continue;
        const AtPaths p = At(u, sr.common_paths, pointwise);
        if (std::isfinite(p.error)) uniform.push_back({double(p.elements), p.error});
    }
    std::sort(uniform.begin(), uniform.end(),
              [](const CurvePoint& a, const CurvePoint& b) { return a.x < b.x; });
    const AtPaths p = At(r, sr.common_paths, pointwise);
    return {p.elements, p.error, LogLogAt(uniform, double(p.elements)),
            LogLogAt(uniform, 4.0 * double(p.elements))};
}

// The second: at equal wall time (or equal paths), the lowest error of any adaptive
// budget against the lowest of any uniform mesh, at 21 times spread evenly in log time
// over the last decade before the shortest element run's end; the worst ratio and the
// one at that end.
struct EnvelopeRatios {
    double worst = NAN, end = NAN;
};
EnvelopeRatios AtEqualTime(const SceneRuns& sr, bool by_paths, bool pointwise) {
    auto lowest = [&](const std::string& series, double x) {
        double best = INFINITY;
        for (const Run& r : sr.runs) {
            if (r.series != series) continue;
            const double v = LogLogAt(r.Curve(by_paths, pointwise), x);
            if (std::isfinite(v)) best = std::min(best, v);
        }
        return best;
    };
    double last = INFINITY;
    for (const Run& r : sr.runs) {
        if (r.series == "classic") continue;
        const RunSample& s = r.samples.back();
        last = std::min(last, by_paths ? double(s.paths) : s.seconds);
    }
    EnvelopeRatios e;
    if (!std::isfinite(last)) return e;
    for (int k = 20; k >= 0; --k) {
        const double x = last * std::pow(10.0, -k / 20.0);
        const double ratio = lowest("adaptive", x) / lowest("uniform", x);
        if (!std::isfinite(ratio)) continue;
        e.worst = std::isfinite(e.worst) ? std::max(e.worst, ratio) : ratio;
        if (k == 0) e.end = ratio;
    }
    return e;
}

void Targets(const SceneRuns& sr, std::ostream& md) {
    auto both = [](double a, double b) { return Ratio(a) + " (" + Ratio(b) + ")"; };
    md << "\n| adaptive budget | elements | error | uniform, same elements | uniform, 4× "
          "elements | ratio to 4× (target ≤ 1) |\n| ---: | ---: | ---: | ---: | ---: | "
          "---: "
          "|\n";
    for (const Run& r : sr.runs) {
        if (r.series != "adaptive") continue;
        const CountRatios t = AtEqualCount(sr, r, false), w = AtEqualCount(sr, r, true);
        md << "| " << Fmt("%.0f", r.parameter) << " | " << t.elements << " | "
           << Value(t.error) << " | " << Value(t.same) << " | " << Value(t.four) << " | "
           << both(t.error / t.four, w.error / w.four) << " |\n";
    }
    const EnvelopeRatios time = AtEqualTime(sr, false, false),
                         time_w = AtEqualTime(sr, false, true),
                         paths = AtEqualTime(sr, true, false),
                         paths_w = AtEqualTime(sr, true, true);
    md << "\nEqual wall time, the best adaptive budget against the best uniform mesh at "
          "each time (target < 1): worst ratio "
       << both(time.worst, time_w.worst) << ", at the end " << both(time.end, time_w.end)
       << "; at equal paths instead: worst " << both(paths.worst, paths_w.worst)
       << ", at the end " << both(paths.end, paths_w.end) << ".\n";
}

// The third target, from the pairs: the split box's time to first reach the error the
// unsplit run ends at, loading and grouping included, over the unsplit run's time with
// its own loading and grouping. Each pair is played back to back, so that the machine's
// speed, which drifts over the minutes of the chart, is the same for both.
void SplitTarget(const SceneRuns& split, std::ostream& md) {
    md << "\n| adaptive budget | unsplit: error, seconds (loading and grouping), paths | "
          "split: seconds to that error (loading and grouping) | "
          "time ratio (target ≤ 1.2) | walks' time ratio | path ratio | "
          "same error at each batch |\n"
          "| ---: | ---: | ---: | ---: | ---: | ---: | --- |\n";
    for (const auto& [c, index] : split.pairs) {
        const Run& s = split.runs[index];
        const RunSample& end = c.samples.back();
        const double coarse_total = c.prep_seconds + end.seconds;
        const std::optional<double> t = FirstReachesAt(s.Curve(false), end.error);
        const std::optional<double> tw =
            FirstReachesAt(s.Curve(false, true), end.pointwise);
        const std::optional<double> p = FirstReachesAt(s.Curve(true), end.error);
        // The split box is grouped back into the unsplit one's patches, corners in the
        // same order, so each batch both played should end at the same error, digit for
        // digit (a run's last batch, cut by its clock, may have fewer paths).
        const size_t common = std::min(c.samples.size(), s.samples.size());
        bool same = common > 0;
        for (size_t k = 0; same && k < common; ++k) {
            const RunSample &a = c.samples[k], &b = s.samples[k];
            same = a.paths == b.paths
                       ? a.error == b.error
                       : k + 1 == c.samples.size() || k + 1 == s.samples.size();
        }
        md << "| " << Fmt("%.0f", c.parameter) << " | " << Fmt("%.3g", end.error) << ", "
           << Fmt("%.2f s", coarse_total) << " (" << Fmt("%.3f s", c.prep_seconds)
           << "), " << Fmt("%.3g", double(end.paths)) << " | "
           << (t ? Fmt("%.2f s", s.prep_seconds + *t) + " (" +
                       Fmt("%.3f s", s.prep_seconds) + ")"
                 : "not reached")
           << " | " << Ratio(t ? (s.prep_seconds + *t) / coarse_total : NAN) << " ("
           << Ratio(tw ? (s.prep_seconds + *tw) / coarse_total : NAN) << ") | "
           << Ratio(t ? *t / end.seconds : NAN) << " | "
           << Ratio(p ? *p / double(end.paths) : NAN) << " | " << (same ? "yes" : "no")
           << " |\n";
    }
}

}  // namespace

void ChartsElements(const ElementChartsArgs& a, std::ostream& md, std::ostream& log) {
    namespace fs = std::filesystem;
    fs::create_directories(a.out);
    const Sizes z = a.quick ? QuickSizes() : FullSizes();
    const double run_seconds = a.quick ? std::min(a.seconds, 0.3) : a.seconds;
    std::map<std::string, std::unique_ptr<FineReference>> references;
    std::vector<SceneRuns> all;
    md << "\n### Adaptive elements against uniform meshes\n\n"
       << "The error of the displayed function (`server/engine/displayed_error.h`): the "
          "relative L2 norm over the non-emitting surfaces of the displayed B minus a "
          "fine "
          "reference. *error* is the projected measure (the displayed B's mean over each "
          "reference patch against the reference's B), *pointwise* the same at "
          "each sample point against the reference reconstructed linearly on its patch; "
          "targets are by the projected measure, by the pointwise one in parentheses. "
          "*Adaptive*: top cells of "
       << z.initial_edge
       << " m refined up to the element "
          "budget (`solve --adaptive --max-edge "
       << z.initial_edge
       << " --max-patches N`, "
          "on the input as given, grouped); *uniform elements*: the same elements, "
          "scoring "
          "and smooth picture with refinement off (top cells of the edge, the first pass "
          "beyond the run); *classic*: `solve --max-edge h` (discrete transitions) shown "
          "flat. Every run: "
       << run_seconds << " s of walks (" << 2 * run_seconds
       << " s on the over-tessellated box; measuring not counted), seed 1, batches "
          "growing 1.3-fold from "
       << z.first_batch
       << " paths; *reported* is the solve's "
          "own estimate of its noise. Equal element count compares at the scene's common "
          "path count (the fewest any element run played), interpolating in log-log; "
          "equal "
          "time takes the lowest error of any adaptive budget against the lowest of any "
          "uniform mesh at each time over the last decade of the runs.\n";
    for (const ChartScene& cs : Scenes(a.quick)) {
        std::unique_ptr<FineReference>& ref = references[cs.surfaces];
        if (!ref) {
            ref = MakeFineReference(cs.surfaces, z);
            log << "adaptive charts: reference " << cs.surfaces << " --max-edge "
                << z.reference_edge << ": " << ref->scene.num_patches() << " patches, "
                << ref->rays_per_patch << " rays per patch x 2 seeds, own error "
                << Fmt("%.3g", ref->own_error) << ", " << ref->samples.size()
                << " sample points, " << Fmt("%.1f s", ref->seconds) << "\n";
            md << "\nReference for " << cs.surfaces
               << ": `radiosity reference --max-edge " << z.reference_edge << "` ("
               << ref->scene.num_patches() << " patches), the "
               << "mean of two seeds of " << ref->rays_per_patch
               << " rays per patch; its own error " << Fmt("%.3g", ref->own_error) << "; "
               << ref->samples.size() << " sample points.\n";
        }
        SceneRuns sr;
        sr.scene = cs;
        const Scene input = LoadScene(cs.spec, {});
        sr.input_patches = input.num_patches();
        Grouping grouping = GroupCoplanarPatches(input);
        sr.grouped_patches = grouping.scene.num_patches();
        const Solvable grouped(std::move(grouping.scene), *ref);
        const double seconds = run_seconds * cs.seconds_factor;
        const bool split = cs.spec.find("split=") != std::string::npos;
        for (size_t budget : z.budgets) {
            const SolveOptions o = ElementOptions(z.initial_edge, budget, true);
            AdaptiveOptions unbounded = o.adaptive;  // the top cells, whatever the budget
            unbounded.max_elements = std::numeric_limits<size_t>::max();
            const size_t start = ElementMesh(grouped.scene, unbounded).num_leaves();
            if (start >= budget) {
                log << "  " << cs.name << ": budget " << budget
                    << " skipped: the top cells "
                    << "are already " << start << " elements\n";
                continue;
            }
            if (!split) {
                sr.runs.push_back(
                    Play(grouped, *ref, o, seconds, z, "adaptive", double(budget)));
                continue;
            }
            // The over-tessellated box: first the unsplit box for the run's time, then
            // the split box for twice as long, each loaded and grouped afresh.
            const std::unique_ptr<Solvable> coarse = LoadGrouped(cs.surfaces, *ref);
            Run c = Play(*coarse, *ref, o, run_seconds, z, "adaptive", double(budget));
            c.prep_seconds = coarse->prep_seconds;
            const std::unique_ptr<Solvable> fine = LoadGrouped(cs.spec, *ref);
            sr.runs.push_back(
                Play(*fine, *ref, o, seconds, z, "adaptive", double(budget)));
            sr.runs.back().prep_seconds = fine->prep_seconds;
            sr.pairs.emplace_back(std::move(c), sr.runs.size() - 1);
        }
        for (double h : z.edges) {
            sr.runs.push_back(Play(grouped, *ref, ElementOptions(h, 10'000'000, false),
                                   seconds, z, "uniform", h));
        }
        if (cs.classic) {
            for (double h : z.classic) {
                BuildOptions build;
                build.max_edge = h;
                const Solvable classic(LoadScene(cs.spec, build), *ref);
                sr.runs.push_back(
                    Play(classic, *ref, SolveOptions{}, seconds, z, "classic", h));
            }
        }
        sr.common_paths = std::numeric_limits<double>::infinity();
        for (const Run& r : sr.runs) {
            if (r.series != "classic") {
                sr.common_paths =
                    std::min(sr.common_paths, double(r.samples.back().paths));
            }
            const RunSample& s = r.samples.back();
            log << "  " << cs.name << ": " << r.Label() << ": " << s.elements
                << " elements, " << s.paths << " paths, " << Fmt("%.2f s", s.seconds)
                << ", error " << Fmt("%.3g", s.error) << " (pointwise "
                << Fmt("%.3g", s.pointwise) << ", reported " << Fmt("%.3g", s.reported)
                << ")\n";
        }
        WriteFiles(a, sr);
        Summarize(sr, md);
        Targets(sr, md);
        all.push_back(std::move(sr));
    }
    for (const SceneRuns& s : all) {
        if (s.pairs.empty()) continue;
        md << "\nOver-tessellated input: " << s.scene.spec << " against "
           << s.scene.surfaces
           << ", adaptive runs of the same budget played back to back, each input loaded "
              "and grouped afresh (its seconds in parentheses, counted in its time):\n";
        SplitTarget(s, md);
    }
}

}  // namespace rad::cli
