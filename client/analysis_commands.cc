#include "client/analysis_commands.h"

#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "client/chart_util.h"
#include "client/console.h"
#include "client/convergence.h"
#include "client/element_charts.h"
#include "client/local_commands.h"
#include "engine/error.h"
#include "engine/linear_solve.h"
#include "engine/obj_loader.h"
#include "engine/output.h"
#include "engine/progressive_solve.h"
#include "engine/ray_caster.h"
#include "engine/region.h"
#include "engine/scene_analysis.h"
#include "engine/solver.h"
#include "engine/sparse_form_factors.h"
#include "engine/survival.h"
#include "engine/variance_prediction.h"
#include "engine/walk.h"

namespace rad::cli {
namespace {

using Clock = std::chrono::steady_clock;
struct Loaded {
    Scene scene;
    std::unique_ptr<RayCaster> caster;
    std::unique_ptr<SceneAnalysis>
        analysis;  // what the solves' policies are computed from
    explicit Loaded(Scene s)
        : scene(std::move(s)),
          caster(MakeEmbreeRayCaster(scene)),
          analysis(std::make_unique<SceneAnalysis>(scene, *caster)) {}
};

// Rays per patch for a reference: enough that the reference's own error is well below the
// errors being measured, bounded in total work.
uint32_t DefaultReferenceRays(size_t patches) {
    return uint32_t(std::clamp<double>(3e7 / double(patches), 1000, 200000));
}

struct Reference {
    SparseRows f;
    ReferenceSolution solution;
    uint32_t rays_per_patch = 0;
    double seconds = 0;
};

Reference MakeReference(const Loaded& l, uint32_t rays_per_patch, uint64_t seed) {
    Reference r;
    auto t0 = Clock::now();
    FormFactorOptions o;
    o.rays_per_patch =
        rays_per_patch ? rays_per_patch : DefaultReferenceRays(l.scene.num_patches());
    o.seed = seed;
    r.rays_per_patch = o.rays_per_patch;
    r.f = EstimateFormFactors(l.scene, *l.caster, o);
    r.solution = SolveReference(l.scene, r.f);
    r.seconds = Seconds(t0);
    return r;
}

// The patches an error is measured on: the region, or else every patch that does not emit
// (an emitter's B is mostly its exactly known E, and a small bright light would otherwise
// dominate the norm), or every patch when all emit.
std::vector<uint32_t> MeasuredPatches(const Scene& scene, const Region* region) {
    return region ? region->patches : NonEmittingPatches(scene);
}

// ---------------------------------------------------------------- methods for the chart

struct Method {
    std::string name;  // as given, e.g. "shooting/reflectance"
    Estimator estimator = Estimator::kShooting;
    Starts starts = Starts::kUniform;
    bool light_sampling = false;  // gathering-light
    // kAuto: quasi-random shooting, pseudo-random gathering (walk_options.h);
    // shooting-random asks for pseudo-random shooting.
    Sampler sampler = Sampler::kAuto;
    std::string policy = "reflectance";
};

Method ParseMethod(const std::string& text) {
    Method m;
    m.name = text;
    size_t slash = text.find('/');
    std::string est = text.substr(0, slash);
    if (slash != std::string::npos) m.policy = text.substr(slash + 1);
    if (est == "shooting" || est == "shooting-random") {
        m.estimator = Estimator::kShooting;
        if (est == "shooting-random") m.sampler = Sampler::kRandom;
    } else if (est == "gathering" || est == "gathering-area" ||
               est == "gathering-light") {
        m.estimator = Estimator::kGathering;
        m.starts = est == "gathering-area" ? Starts::kArea : Starts::kUniform;
        m.light_sampling = est == "gathering-light";
    } else {
        ThrowInvalid("method '" + text +
                     "': expected shooting/POLICY (quasi-random paths), "
                     "shooting-random/POLICY (pseudo-random), gathering/POLICY, "
                     "gathering-area/POLICY or gathering-light/POLICY");
    }
    PolicySpec::Parse(m.policy);  // validate early
    return m;
}

struct Sample {
    double seconds, error, reported;
    uint64_t paths, rays;  // rays: the walk's and the shadow rays
};

struct MethodRun {
    Method method;
    std::vector<Sample> samples;
    // The rate of convergence (convergence.h), fitted over the samples after slope_after
    // seconds: the first 10% of the run's time, and a pilot, are left out. NaN when too
    // few samples remain.
    double slope = 0;
    double slope_after = 0;
    bool flagged = false;  // variance infinite or its estimate unreliable
    std::string note;  // the variance warning, a switch that did not apply (for the log)
};

// Plays `method` for `seconds`, sampling the error after every batch (batches growing
// 1.3-fold, evenly spread over log time). Gathering with radiosity-driven survival first
// shoots (alpha = R) for a fifth of the time and then switches to its policy, evaluated
// from the running estimate; both phases pool. The slope of the error is fitted after the
// first tenth of the time, or after the pilot where there is one (its last pilot-only
// sample), so that neither the start's few paths nor the switch bend it.
MethodRun RunMethod(const Loaded& l, const Reference& ref, const Method& method,
                    double seconds, uint64_t seed, const Region* region) {
    const Scene& scene = l.scene;
    MethodRun run;
    run.method = method;
    const std::vector<uint32_t> measured = MeasuredPatches(scene, region);
    const PolicySpec spec = PolicySpec::Parse(method.policy);
    const bool pilot = spec.needs_estimate();
    if (pilot) run.method.name += " (after 20% shooting)";
    SolveOptions o;
    o.walk.estimator = pilot ? Estimator::kShooting : method.estimator;
    o.walk.starts = method.starts;
    o.walk.light_sampling = !pilot && method.light_sampling;
    o.walk.sampler = method.sampler;
    o.walk.seed = seed;
    o.policy = pilot ? PolicySpec::Parse("reflectance") : spec;
    if (region) o.region = region->text;
    o.stopping.max_seconds = seconds;
    o.batch_paths = 2048;
    o.batch_growth = 1.3;
    ProgressiveSolve solve(scene, *l.caster, *l.analysis, o);
    // The variance check's rays are not the method's: they would share the cores with its
    // walks while the clock runs.
    solve.WaitForVerdicts();
    bool switched = !pilot;
    double pilot_end = 0;
    const auto t0 = Clock::now();
    for (double t = 0; solve.StopReason(t).empty();) {
        solve.RunBatch({}, t);
        t = Seconds(t0);
        run.samples.push_back(
            {t, MeasuredError(scene, solve.solver().Results(), ref.solution.radiosity, measured),
             RelativeError(solve.solver(), measured), solve.solver().stats().paths,
             solve.solver().stats().rays + solve.solver().stats().shadow_rays});
        if (!switched && t >= 0.2 * seconds) {
            SolveChange change;
            change.policy = spec;
            change.walk = WalkChange{
                method.estimator, method.starts, {}, {}, method.light_sampling};
            solve.ScheduleChange(std::move(change));
            switched = true;
            pilot_end = t;  // the change applies at the next boundary
        }
    }
    solve.WaitForVerdicts();
    run.slope_after = std::max(0.1 * run.samples.back().seconds, pilot_end);
    std::vector<TimedError> points;
    for (const Sample& s : run.samples) points.push_back({s.seconds, s.error});
    run.slope = ConvergenceSlope(points, run.slope_after);
    const VarianceVerdict verdict = solve.Progress(Seconds(t0)).variance;
    run.flagged = verdict.unreliable;
    if (run.flagged) run.note = verdict.warning;
    for (const SolveNotice& n : solve.TakeNotices()) {
        // A switch that could not apply leaves the run to its first policy: say so.
        if (n.kind == SolveNotice::Kind::kWarning &&
            n.text.find("not applied") != std::string::npos) {
            run.note += (run.note.empty() ? "" : "; ") + n.text;
        }
    }
    return run;
}

// First time at which the error stays below `level` for the rest of the run.
std::optional<double> TimeToReach(const MethodRun& run, double level) {
    std::optional<double> t;
    for (const Sample& s : run.samples) {
        if (s.error < level) {
            if (!t) t = s.seconds;
        } else {
            t.reset();
        }
    }
    return t;
}

double FinalEfficiency(const MethodRun& run) {
    const Sample& s = run.samples.back();
    return s.error > 0 ? 1 / (s.error * s.error * s.seconds) : 0;
}

std::string Slug(const std::string& s) {
    std::string out;
    for (char c : s) out += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
    return out;
}

struct ChartArgs {
    std::string scene;
    double max_edge = 0;
    double seconds = 5;
    std::vector<std::string> methods;
    std::string region;
    std::string out = "charts";
    std::string name = "chart";
    uint32_t reference_rays = 0;
    uint64_t seed = 1;
};

const std::vector<std::string> kDefaultMethods = {
    "shooting/reflectance",        "shooting-random/reflectance",
    "shooting/constant:0.5",       "shooting/constant:0.9",
    "shooting/infinite:4",         "shooting/infinite:12",
    "gathering/reflectance",       "gathering-area/reflectance",
    "gathering-light/reflectance", "gathering/radiosity-driven",
};

// "-0.52", or "—" where there is no slope.
std::string SlopeText(double slope) {
    return std::isnan(slope) ? "—" : Fmt("%.2f", slope);
}

// Runs the matrix, writes NAME.csv, NAME_efficiency.csv and two PNG charts into `out`,
// and returns the runs (for summaries).
std::vector<MethodRun> Chart(const ChartArgs& a, std::ostream& log) {
    BuildOptions build;
    build.max_edge = a.max_edge;
    // A misspelt method fails before the reference is built.
    std::vector<Method> methods;
    for (const std::string& m : a.methods.empty() ? kDefaultMethods : a.methods)
        methods.push_back(ParseMethod(m));
    Loaded l(LoadScene(a.scene, build));
    std::optional<Region> region;
    if (!a.region.empty()) region = ParseRegion(l.scene, a.region);
    Reference ref = MakeReference(l, a.reference_rays, 0x5eed);
    log << a.name << ": " << a.scene << " (" << l.scene.num_patches()
        << " patches), reference " << ref.rays_per_patch << " rays/patch, "
        << ref.f.nonzeros() << " form factors, " << Fmt("%.1f s", ref.seconds) << "\n";
    std::vector<MethodRun> runs;
    for (const Method& m : methods) {
        runs.push_back(
            RunMethod(l, ref, m, a.seconds, a.seed, region ? &*region : nullptr));
        if (!runs.back().note.empty()) {
            log << "  " << runs.back().method.name << ": " << runs.back().note << "\n";
        }
    }
    namespace fs = std::filesystem;
    fs::create_directories(a.out);
    {
        std::ofstream csv(fs::path(a.out) / (a.name + ".csv"));
        csv << "method,seconds,paths,rays,rms_error,reported_error\n";
        for (const auto& r : runs) {
            for (const auto& s : r.samples) {
                csv << r.method.name << ',' << s.seconds << ',' << s.paths << ','
                    << s.rays << ',' << s.error << ',' << s.reported << '\n';
            }
        }
        std::ofstream eff(fs::path(a.out) / (a.name + "_efficiency.csv"));
        // slope: of log error against log time after slope_after_s seconds (RunMethod);
        // empty where too few samples remain.
        eff << "method,efficiency,rays_per_path,final_error,flagged,slope,"
               "slope_after_s\n";
        for (const auto& r : runs) {
            const Sample& s = r.samples.back();
            eff << '"' << r.method.name << "\"," << FinalEfficiency(r) << ','
                << double(s.rays) / s.paths << ',' << s.error << ',' << int(r.flagged)
                << ',';
            if (!std::isnan(r.slope)) eff << r.slope;
            eff << ',' << r.slope_after << '\n';
        }
    }
    // error vs time, log-log, one curve per method (reported error dashed)
    {
        std::ofstream gp(fs::path(a.out) / (a.name + ".gp"));
        // gnuplot's colours repeat after eight, and the default matrix has ten methods.
        gp << "set terminal pngcairo size 1200,650 font 'sans,10'\n"
           << "set linetype 9 lc rgb '#8b4513'\nset linetype 10 lc rgb '#ff69b4'\n"
           << "set linetype 11 lc rgb '#808080'\nset linetype 12 lc rgb '#6b8e23'\n"
           << "set output '" << (fs::path(a.out) / (a.name + "_error.png")).string()
           << "'\n"
           << "set datafile separator ','\nset logscale xy\nset grid\nset key outside "
              "right\n"
           << "set xlabel 'wall time (s, 2 threads)'\n"
           << "set ylabel 'area-weighted relative RMS error of B"
           << (region ? " on the region" : "") << "'\nset title '" << a.scene << ", "
           << l.scene.num_patches()
           << " patches: error against the reference (solid), reported (dotted)'\nplot ";
        for (size_t k = 0; k < runs.size(); ++k) {
            const std::string f =
                (fs::path(a.out) / (a.name + "_" + Slug(runs[k].method.name) + ".dat"))
                    .string();
            std::ofstream dat(f);
            for (const auto& s : runs[k].samples)
                dat << s.seconds << ',' << s.error << ',' << s.reported << '\n';
            // noenhanced: a region's name (far_wall) is not a subscript.
            gp << (k ? ", " : "") << "'" << f << "' using 1:2 with lines lw 2 lc "
               << k + 1 << " title '" << runs[k].method.name
               << (runs[k].flagged ? " (flagged)" : "") << ", slope "
               << SlopeText(runs[k].slope) << "' noenhanced, '" << f
               << "' using 1:3 with lines dt 3 lc " << k + 1 << " notitle";
        }
        gp << "\n";
        gp << "set output '" << (fs::path(a.out) / (a.name + "_efficiency.png")).string()
           << "'\n"
           << "unset logscale\nset logscale y\nset style fill solid 0.6\nset boxwidth "
              "0.7\n"
           << "set key off\nset xtics rotate by -30 noenhanced\n"
           << "set ylabel 'efficiency 1/(error^2 x time)'\n"
           << "set xlabel ''\nset title '" << a.scene << ": efficiency per method'\n"
           << "plot '" << (fs::path(a.out) / (a.name + "_efficiency.csv")).string()
           << "' every ::1 using 0:2:xtic(1) with boxes lc 3\n";
    }
    RunGnuplot(fs::path(a.out) / (a.name + ".gp"));
    return runs;
}

void PrintRuns(const std::vector<MethodRun>& runs, std::ostream& out) {
    out << "| method | paths | rays/path | error | reported | efficiency | slope | to 1% "
           "| to 0.5% |\n"
        << "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n";
    for (const auto& r : runs) {
        const Sample& s = r.samples.back();
        auto t1 = TimeToReach(r, 0.01), t05 = TimeToReach(r, 0.005);
        out << "| " << r.method.name << (r.flagged ? " ⚠" : "") << " | " << s.paths
            << " | " << Fmt("%.2f", double(s.rays) / s.paths) << " | "
            << Fmt("%.3g", s.error) << " | " << Fmt("%.3g", s.reported) << " | "
            << Fmt("%.3g", FinalEfficiency(r)) << " | " << SlopeText(r.slope) << " | "
            << (t1 ? Fmt("%.2f s", *t1) : "—") << " | "
            << (t05 ? Fmt("%.2f s", *t05) : "—") << " |\n";
    }
}

// ------------------------------------------------------------------------- Figure 3

struct Figure3Point {
    double r, alpha, inverse_efficiency, analytic;
    bool reliable;
};

// Inverse efficiency (variance x cost) of shooting with constant alpha on a closed box of
// uniform reflectance R (builtin:furnace:r=R, 24 patches), over alpha in (R^2, 1).
std::vector<Figure3Point> Figure3(double r, uint64_t rays, uint64_t seed) {
    BuildOptions build;
    build.max_edge = 0.5;
    Loaded l(LoadScene("builtin:furnace:r=" + Fmt("%g", r), build));
    std::vector<Figure3Point> out;
    const int steps = 16;
    const double lo = std::log(r * r * 1.04), hi = std::log(0.97);
    for (int k = 0; k <= steps; ++k) {
        double alpha = std::exp(lo + (hi - lo) * k / steps);
        WalkOptions wo;
        wo.seed = seed + k;
        // The paper's figure and its closed form are for independent paths.
        wo.sampler = Sampler::kRandom;
        Solver solver(
            l.scene, *l.caster, wo,
            MakeSurvivalPolicy(
                l.scene, PolicySpec::Parse("constant:" + Fmt("%.6f", alpha)), false));
        const double cost = 1 / (1 - alpha);
        solver.RunBatch(std::max<uint64_t>(10000, uint64_t(double(rays) / cost)));
        double var = 0;
        for (size_t i = 0; i < l.scene.num_patches(); ++i) {
            var += l.scene.area(i) * solver.Result(i).variance[0] *
                   double(solver.accumulator().paths(i));
        }
        var /= l.scene.total_area();
        Figure3Point p;
        p.r = r;
        p.alpha = alpha;
        p.inverse_efficiency = var * solver.stats().mean_path_length();
        p.analytic = 1 / (1 - r * r / alpha) / (1 - alpha);
        p.reliable = std::pow(r, 4) / std::pow(alpha, 3) < 1;
        out.push_back(p);
    }
    // Normalise both to their smallest value on the grid.
    double m = 1e300, a = 1e300;
    for (const auto& p : out)
        m = std::min(m, p.inverse_efficiency), a = std::min(a, p.analytic);
    for (auto& p : out) p.inverse_efficiency /= m, p.analytic /= a;
    return out;
}

// Minimum of a parabola through the lowest point and its neighbours (in log alpha).
double MinimumAlpha(const std::vector<Figure3Point>& pts) {
    size_t k = 0;
    for (size_t i = 1; i < pts.size(); ++i) {
        if (pts[i].inverse_efficiency < pts[k].inverse_efficiency) k = i;
    }
    if (k == 0 || k + 1 == pts.size()) return pts[k].alpha;
    double x0 = std::log(pts[k - 1].alpha), x1 = std::log(pts[k].alpha),
           x2 = std::log(pts[k + 1].alpha);
    double y0 = pts[k - 1].inverse_efficiency, y1 = pts[k].inverse_efficiency,
           y2 = pts[k + 1].inverse_efficiency;
    double d = (x0 - x1) * (x0 - x2) * (x1 - x2);
    double A = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / d;
    double B = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / d;
    if (!(A > 0)) return pts[k].alpha;
    return std::exp(-B / (2 * A));
}

// ------------------------------------------------------------------------- commands

struct ReferenceArgs {
    std::string scene, csv;
    double max_edge = 0;
    uint32_t rays = 0;
    uint64_t seed = 0x5eed;
    bool check = false;
};

int ReferenceCommand(const ReferenceArgs& a) {
    Loaded l(LoadWithWarnings(a.scene, a.max_edge));
    Reference ref = MakeReference(l, a.rays, a.seed);
    std::printf(
        "scene %s: %zu patches; %u rays per patch, %zu form factors (%.1f MiB), %.2f s\n",
        l.scene.name().c_str(), l.scene.num_patches(), ref.rays_per_patch,
        ref.f.nonzeros(), ref.f.MemoryBytes() / 1048576.0, ref.seconds);
    if (a.check) {
        // A second reference with another seed: half their squared difference estimates
        // the reference's own squared error.
        Reference other = MakeReference(l, a.rays, a.seed + 1);
        double num = 0, den = 0;
        for (uint32_t i : MeasuredPatches(l.scene, nullptr)) {
            for (int c = 0; c < 3; ++c) {
                double d = ref.solution.radiosity[i][c] - other.solution.radiosity[i][c];
                num += l.scene.area(i) * d * d / 2;
                den += l.scene.area(i) * std::pow(ref.solution.radiosity[i][c], 2);
            }
        }
        std::printf(
            "estimated relative RMS error of the reference (non-emitting patches): "
            "%.3g\n",
            std::sqrt(num / den));
    }
    if (!a.csv.empty()) {
        std::vector<PatchResult> results(l.scene.num_patches());
        for (size_t i = 0; i < results.size(); ++i)
            results[i].radiosity = ref.solution.radiosity[i];
        WriteCsvFile(a.csv, l.scene, results);
    }
    return 0;
}

struct PredictArgs {
    std::string scene, policy = "reflectance", estimator = "shooting", csv;
    double max_edge = 0;
    bool no_clamp = false;
    uint32_t rays = 0;
    uint64_t measure = 0;  // paths of a solve to compare the prediction with
};

int PredictCommand(const PredictArgs& a) {
    Loaded l(LoadWithWarnings(a.scene, a.max_edge));
    // Predictions need a far less exact F than a reference: the variances are smooth in
    // F.
    const uint32_t rays =
        a.rays ? a.rays
               : uint32_t(std::clamp<double>(4e6 / l.scene.num_patches(), 256, 20000));
    Reference ref = MakeReference(l, rays, 0x5eed);
    std::vector<RgbD> b(l.scene.num_patches());
    for (size_t i = 0; i < b.size(); ++i)
        b[i] = ref.solution.radiosity[i] - RgbD(l.scene.emission(i));
    const PolicySpec spec = PolicySpec::Parse(a.policy);
    std::vector<double> importance;
    PolicyContext ctx;
    // radiosity-driven follows the given result, or else the reference.
    if (spec.kind == PolicySpec::Kind::kRadiosityDriven && !spec.path.empty()) {
        b = ReadReflectedCsv(spec.path, l.scene);
    }
    ctx.reflected = &b;
    if (spec.needs_importance()) {
        importance =
            ReceivedImportance(l.scene, ref.f, ParseRegion(l.scene, spec.region).patches);
        ctx.importance = &importance;
    }
    SurvivalPolicy policy = MakeSurvivalPolicy(l.scene, spec, !a.no_clamp, ctx);
    const Estimator est =
        a.estimator == "gathering" ? Estimator::kGathering : Estimator::kShooting;
    Prediction p = Predict(l.scene, ref.f, ref.solution, policy, est);
    std::printf("scene %s: %zu patches, estimator %s, policy %s\n",
                l.scene.name().c_str(), l.scene.num_patches(), a.estimator.c_str(),
                policy.description.c_str());
    std::printf(
        "spectral radius rho(diag(R^2/alpha) F)   %.4f  (heuristic (R^2/alpha)_ave "
        "%.4f)\n",
        p.rho, p.ratio_ave);
    std::printf("fourth-moment radius rho(diag(R^4/alpha^3) F) %.4f\n", p.rho_fourth);
    std::printf("expected cost                %.4f rays per path\n", p.cost);
    std::printf(
        "area-weighted variance       %.6g %.6g %.6g (of B, per path of the budget)\n",
        p.area_variance[0], p.area_variance[1], p.area_variance[2]);
    std::printf("predicted efficiency         %.6g (1 / (variance x cost))\n",
                p.efficiency);
    for (const auto& w : policy.Warnings()) Warn(w);
    if (!p.variance_exists()) {
        Warn("the variance of this policy is INFINITE (rho >= 1)");
    } else if (!p.variance_estimate_reliable()) {
        Warn(
            "a solve's reported variance would be UNRELIABLE (fourth-moment radius >= "
            "1)");
    }
    if (a.measure > 0) {
        // Measured variance of one path's score (reported variance x paths) over the
        // predicted one, per patch and channel: area-weighted mean and the median. The
        // closed forms are for independent paths, so these are pseudo-random.
        WalkOptions wo;
        wo.estimator = est;
        wo.sampler = Sampler::kRandom;
        Solver solver(l.scene, *l.caster, wo, policy);
        auto t0 = Clock::now();
        solver.RunBatch(a.measure);
        std::vector<double> ratios;
        double weighted = 0, area = 0;
        for (size_t i = 0; i < l.scene.num_patches(); ++i) {
            PatchResult r = solver.Result(i);
            for (int c = 0; c < 3; ++c) {
                if (!(p.variance[i][c] > 0) || !std::isfinite(p.variance[i][c])) continue;
                double ratio = r.variance[c] * double(solver.accumulator().paths(i)) /
                               p.variance[i][c];
                ratios.push_back(ratio);
                weighted += l.scene.area(i) * ratio;
                area += l.scene.area(i);
            }
        }
        std::sort(ratios.begin(), ratios.end());
        std::printf(
            "measured / predicted variance over %llu paths (%.2f s): area-weighted mean "
            "%.4f, median %.4f over %zu patch-channels; measured cost %.4f rays/path\n",
            (unsigned long long)a.measure, Seconds(t0), area > 0 ? weighted / area : 0.0,
            ratios.empty() ? 0.0 : ratios[ratios.size() / 2], ratios.size(),
            solver.stats().mean_path_length());
        if (policy.biased()) {
            Warn(
                "the prediction is for the uncapped walk; the length cap lowers the "
                "measured "
                "variance and cost");
        }
    }
    if (!a.csv.empty()) {
        std::ofstream out(a.csv);
        out << "patch,face,area,var_r,var_g,var_b\n";
        for (size_t i = 0; i < l.scene.num_patches(); ++i) {
            out << i << ',' << l.scene.patch(i).face << ',' << l.scene.area(i) << ','
                << p.variance[i][0] << ',' << p.variance[i][1] << ',' << p.variance[i][2]
                << '\n';
        }
    }
    return 0;
}

struct ChartsArgs {
    std::string out = "docs/charts";
    double seconds = 6;
    bool adaptive_only = false;  // only the adaptive elements' measurement
    bool quick = false;          // that measurement small and short (element_charts.h)
};

// The steps of `charts`, one per chart or figure; each appends its part of summary.md
// to `md` and writes its files into a.out.

// The estimator x policy matrix on the Cornell box at about 1,000 patches.
void ChartsCornell(const ChartsArgs& a, std::ostream& md, std::ostream& log) {
    ChartArgs cornell;
    cornell.scene = "builtin:cornell";
    cornell.max_edge = 0.05;
    cornell.seconds = a.seconds;
    cornell.out = a.out;
    cornell.name = "cornell";
    auto runs = Chart(cornell, log);
    md << "### Cornell box, "
       << "max edge 0.05 m, " << a.seconds << " s per method\n\n";
    PrintRuns(runs, md);
}

// A region of interest: the far wall of builtin:rooms.
void ChartsRooms(const ChartsArgs& a, std::ostream& md, std::ostream& log) {
    ChartArgs rooms;
    rooms.scene = "builtin:rooms";
    rooms.max_edge = 0.25;
    rooms.seconds = a.seconds;
    rooms.out = a.out;
    rooms.name = "rooms";
    rooms.region = "material:far_wall";
    rooms.methods = {"shooting/reflectance",
                     "shooting-random/reflectance",
                     "shooting/importance-driven:material:far_wall",
                     "gathering/reflectance",
                     "gathering-light/reflectance",
                     "gathering/radiosity-driven"};
    auto runs = Chart(rooms, log);
    md << "\n### Region of interest: far wall of builtin:rooms, " << a.seconds
       << " s per method (errors on the region)\n\n";
    PrintRuns(runs, md);
}

// Figure 3 of the paper.
void ChartsFigure3(const ChartsArgs& a, std::ostream& md) {
    namespace fs = std::filesystem;
    md << "\n### Figure 3: inverse efficiency against constant alpha (closed box, "
          "uniform R)\n\n"
       << "| R | measured minimum alpha | analytic minimum alpha |\n| --- | ---: | ---: "
          "|\n";
    {
        std::ofstream csv(fs::path(a.out) / "figure3.csv");
        csv << "R,alpha,inverse_efficiency,analytic,reliable\n";
        std::ofstream gp(fs::path(a.out) / "figure3.gp");
        gp << "set terminal pngcairo size 900,600 font 'sans,10'\nset output '"
           << (fs::path(a.out) / "figure3.png").string()
           << "'\nset datafile separator ','\n"
           << "set samples 500\nset xrange [0:1]\n"
           << "set logscale y\nset grid\nset xlabel 'alpha (constant survival "
              "probability)'\n"
           << "set ylabel 'inverse efficiency (variance x cost), normalised'\n"
           << "set title 'Figure 3: measured (points; hollow where the variance estimate "
              "is "
              "unreliable) and [1/(1-R^2/alpha)][1/(1-alpha)] (lines)'\nplot ";
        int k = 0;
        for (double r : {0.3, 0.5, 0.8}) {
            auto pts = Figure3(r, 2'000'000, 1);
            const std::string dat =
                (fs::path(a.out) / ("figure3_" + Fmt("%.1f", r) + ".dat")).string();
            std::ofstream d(dat);
            for (const auto& p : pts) {
                csv << p.r << ',' << p.alpha << ',' << p.inverse_efficiency << ','
                    << p.analytic << ',' << int(p.reliable) << '\n';
                d << p.alpha << ',' << p.inverse_efficiency << ',' << p.analytic << ','
                  << int(p.reliable) << '\n';
            }
            // Analytic minimum on a fine grid.
            double best = 0, best_v = 1e300;
            for (double x = r * r * 1.001; x < 0.999; x += 1e-4) {
                double v = 1 / (1 - r * r / x) / (1 - x);
                if (v < best_v) best_v = v, best = x;
            }
            md << "| " << r << " | " << Fmt("%.3f", MinimumAlpha(pts)) << " | "
               << Fmt("%.3f", best) << " |\n";
            // The analytic curve as a function, normalised to its minimum.
            gp << (k ? ", " : "") << "'" << dat
               << "' using 1:($4==1?$2:1/0) with points pt 7 lc " << k + 1
               << " title 'R = " << r << "', '" << dat
               << "' using 1:($4==0?$2:1/0) with points pt 6 lc " << k + 1 << " notitle, "
               << "[" << r * r * 1.02 << ":0.97] (1/(1-" << r * r << "/x)/(1-x))/"
               << best_v << " with lines lc " << k + 1 << " notitle";
            ++k;
        }
        gp << "\n";
    }
    RunGnuplot(fs::path(a.out) / "figure3.gp");
}

// alpha below R^2: furnace R = 0.5 with alpha = 0.2, unclamped, next to alpha = R.
void ChartsBelowR2(const ChartsArgs& a, std::ostream& md) {
    namespace fs = std::filesystem;
    Loaded l(LoadScene("builtin:furnace", {}));
    std::ofstream dat(fs::path(a.out) / "stability_below_r2.dat");
    std::string flags;
    for (std::string pol : {"reflectance", "constant:0.2"}) {
        SolveOptions o;
        o.policy = PolicySpec::Parse(pol);
        o.clamp = false;
        o.batch_paths = 20000;
        o.stopping.max_paths = 60 * o.batch_paths;
        ProgressiveSolve solve(l.scene, *l.caster, *l.analysis, o);
        while (solve.StopReason(0).empty()) {
            solve.RunBatch();
            const PatchResult r = solve.solver().Result(0);
            dat << pol << ',' << solve.paths_done() << ',' << r.radiosity[0] << ','
                << std::sqrt(r.variance[0]) << '\n';
        }
        dat << "\n\n";
        solve.WaitForVerdicts();
        const VarianceVerdict v = solve.Progress(0).variance;
        if (v.unreliable) flags += v.warning + "; ";
    }
    md << "- **alpha below R²** (furnace, R = 0.5, alpha = 0.2, `--no-clamp`): " << flags
       << "the running estimate and its reported error jump instead of settling "
          "(`stability_below_r2.png`).\n";
    std::ofstream gp(fs::path(a.out) / "stability_below_r2.gp");
    gp << "set terminal pngcairo size 900,500 font 'sans,10'\nset output '"
       << (fs::path(a.out) / "stability_below_r2.png").string()
       << "'\nset datafile separator ','\nset grid\nset logscale x\n"
          "set xlabel 'paths'\nset ylabel 'patch 0: B and reported standard error'\n"
          "set title 'furnace (B = 2): alpha = R (stable) and alpha = 0.2 < R^2 (no "
          "variance)'\n"
          "plot '"
       << (fs::path(a.out) / "stability_below_r2.dat").string()
       << "' index 0 using 2:3 with lines lw 2 title 'B, alpha = R', '' index 0 using "
          "2:4 "
          "with lines title 'reported SE, alpha = R', '' index 1 using 2:3 with lines lw "
          "2 "
          "title 'B, alpha = 0.2', '' index 1 using 2:4 with lines title 'reported SE, "
          "alpha = 0.2', 2 with lines dt 2 lc 0 title 'exact B'\n";
    dat.close();  // gnuplot reads the whole data and script
    gp.close();
    RunGnuplot(fs::path(a.out) / "stability_below_r2.gp");
}

// Reflectance near 1: path length and time to a 1% (estimated relative L2) error.
void ChartsReflectanceNearOne(const ChartsArgs& a, std::ostream& md) {
    namespace fs = std::filesystem;
    std::ofstream dat(fs::path(a.out) / "stability_reflectance.dat");
    md << "- **reflectance near 1** (furnace, alpha = R): ";
    for (double r : {0.5, 0.8, 0.9, 0.95, 0.98, 0.99}) {
        Loaded l(LoadScene("builtin:furnace:r=" + Fmt("%g", r), {}));
        SolveOptions o;
        o.stopping.target_relative_error = 0.01;
        o.batch_paths = 4096;
        ProgressiveSolve solve(l.scene, *l.caster, *l.analysis, o);
        auto t0 = Clock::now();
        while (solve.StopReason(Seconds(t0)).empty()) solve.RunBatch();
        double t = Seconds(t0);
        const WalkStats& st = solve.solver().stats();
        dat << r << ',' << st.mean_path_length() << ',' << 1 / (1 - r) << ',' << t
            << '\n';
        md << "R = " << r << ": " << Fmt("%.1f", st.mean_path_length())
           << " rays/path (1/(1-R) = " << Fmt("%.1f", 1 / (1 - r)) << "), "
           << Fmt("%.3f", t) << " s to 1%; ";
    }
    md << "(`stability_reflectance.png`).\n";
    std::ofstream gp(fs::path(a.out) / "stability_reflectance.gp");
    gp << "set terminal pngcairo size 900,500 font 'sans,10'\nset output '"
       << (fs::path(a.out) / "stability_reflectance.png").string()
       << "'\nset datafile separator ','\nset grid\nset logscale y\nset xlabel 'R'\n"
          "set ylabel 'rays per path; seconds to 1% error'\n"
          "set title 'closed box, alpha = R: cost grows as 1/(1-R)'\nplot '"
       << (fs::path(a.out) / "stability_reflectance.dat").string()
       << "' using 1:2 with linespoints lw 2 title 'measured rays/path', '' using 1:3 "
          "with "
          "lines dt 2 title '1/(1-R)', '' using 1:4 with linespoints title 'seconds to "
          "1%'\n";
    dat.close();  // gnuplot reads the whole data and script
    gp.close();
    RunGnuplot(fs::path(a.out) / "stability_reflectance.gp");
}

// An open scene: escaped energy is accounted for.
void ChartsOpenScene(std::ostream& md) {
    Loaded l(LoadScene("builtin:box:open=1", {}));
    Solver s(l.scene, *l.caster, WalkOptions{},
             MakeSurvivalPolicy(l.scene, PolicySpec::Parse("reflectance"), true));
    s.RunBatch(1'000'000);
    double absorbed = 0;
    for (size_t i = 0; i < l.scene.num_patches(); ++i) {
        double r = l.scene.reflectance(i)[1];
        absorbed += l.scene.area(i) * (1 - r) * s.accumulator().Estimate(i).mean[1] / r;
    }
    double escaped = s.stats().escaped_power[1] / s.stats().paths;
    md << "- **open scene** (box without its front face): "
       << Fmt("%.1f%%", 100.0 * s.stats().escaped / s.stats().rays)
       << " of rays escape; emitted power = absorbed + escaped to "
       << Fmt("%.2f%%", 100 * std::abs(absorbed + escaped - l.scene.total_power()[1]) /
                            l.scene.total_power()[1])
       << ".\n";
}

// A tiny light: gathering, with and without light sampling, against shooting at the
// same time budget.
void ChartsTinyLight(const ChartsArgs& a, std::ostream& md) {
    namespace fs = std::filesystem;
    std::ofstream dat(fs::path(a.out) / "stability_tiny_light.dat");
    md << "- **tiny light** (Cornell box, light side scaled by S at the same power; "
          "error "
          "after "
       << Fmt("%.1f", a.seconds / 3) << " s): ";
    for (double sc : {1.0, 0.5, 0.25, 0.1, 0.05}) {
        ChartArgs c;
        c.scene = "builtin:cornell:light=" + Fmt("%g", sc);
        BuildOptions build;
        Loaded l(LoadScene(c.scene, build));
        Reference ref = MakeReference(l, 200000, 0x5eed);
        double err[3];
        int k = 0;
        for (const char* m : {"shooting/reflectance", "gathering/reflectance",
                              "gathering-light/reflectance"}) {
            MethodRun run = RunMethod(l, ref, ParseMethod(m), a.seconds / 3, 1, nullptr);
            err[k++] = run.samples.back().error;
        }
        dat << sc << ',' << err[0] << ',' << err[1] << ',' << err[2] << '\n';
        md << "S = " << sc << ": shooting " << Fmt("%.2g", err[0]) << ", gathering "
           << Fmt("%.2g", err[1]) << ", with light sampling " << Fmt("%.2g", err[2])
           << "; ";
    }
    md << "(`stability_tiny_light.png`).\n";
    std::ofstream gp(fs::path(a.out) / "stability_tiny_light.gp");
    gp << "set terminal pngcairo size 900,500 font 'sans,10'\nset output '"
       << (fs::path(a.out) / "stability_tiny_light.png").string()
       << "'\nset datafile separator ','\nset grid\nset logscale xy\n"
          "set xlabel 'light size S (side, relative to the published light)'\n"
          "set ylabel 'relative RMS error of B'\n"
          "set title 'Cornell box, equal time: gathering fails as the light "
          "shrinks, unless it samples the light'\nplot '"
       << (fs::path(a.out) / "stability_tiny_light.dat").string()
       << "' using 1:2 with linespoints lw 2 title 'shooting', '' using 1:3 with "
          "linespoints lw 2 title 'gathering', '' using 1:4 with linespoints lw 2 "
          "title 'gathering with light sampling'\n";
    dat.close();  // gnuplot reads the whole data and script
    gp.close();
    RunGnuplot(fs::path(a.out) / "stability_tiny_light.gp");
}

int ChartsCommand(const ChartsArgs& a) {
    namespace fs = std::filesystem;
    fs::create_directories(a.out);
    std::ostringstream md;
    std::ostream& log = std::cerr;

    if (!a.adaptive_only) {
        ChartsCornell(a, md, log);
        ChartsRooms(a, md, log);
        ChartsFigure3(a, md);

        // Where the methods fail.
        md << "\n### Stability\n\n";
        ChartsBelowR2(a, md);
        ChartsReflectanceNearOne(a, md);
        ChartsOpenScene(md);
        ChartsTinyLight(a, md);
    }
    // Adaptive elements against uniform meshes (issue 11), also on its own in
    // adaptive.md, so that `charts --adaptive` can regenerate it alone.
    std::ostringstream adaptive;
    ChartsElements(ElementChartsArgs{a.out, a.seconds, a.quick}, adaptive, log);
    std::ofstream(fs::path(a.out) / "adaptive.md") << adaptive.str();
    md << adaptive.str();
    if (!a.adaptive_only) std::ofstream(fs::path(a.out) / "summary.md") << md.str();
    std::cout << md.str();
    return 0;
}

}  // namespace

struct AnalysisCommands {
    CLI::App* reference = nullptr;
    CLI::App* predict = nullptr;
    CLI::App* chart = nullptr;
    CLI::App* charts = nullptr;
    ReferenceArgs reference_args;
    PredictArgs predict_args;
    ChartArgs chart_args;
    ChartsArgs charts_args;
};

AnalysisCommandsPtr AddAnalysisCommands(CLI::App& app) {
    auto c = std::make_shared<AnalysisCommands>();
    c->reference = app.add_subcommand(
        "reference", "Deterministic solution from ray-cast sparse form factors");
    c->reference
        ->add_option("SCENE", c->reference_args.scene, "an .obj file or builtin:NAME")
        ->required();
    c->reference->add_option("--max-edge", c->reference_args.max_edge, "subdivide faces")
        ->check(CLI::PositiveNumber);
    c->reference
        ->add_option("--rays-per-patch", c->reference_args.rays,
                     "rays cast from each patch (default: about 3e7 in all)")
        ->check(CLI::Range(1, 100000000));
    c->reference->add_option("--seed", c->reference_args.seed, "random seed of the rays");
    c->reference->add_option("--csv", c->reference_args.csv,
                             "write B per patch (var = 0)");
    c->reference->add_flag("--check", c->reference_args.check,
                           "estimate the reference's own error from a second seed");

    c->predict = app.add_subcommand(
        "predict", "Closed-form variance, cost and spectral radii of a survival policy");
    c->predict->add_option("SCENE", c->predict_args.scene, "an .obj file or builtin:NAME")
        ->required();
    c->predict->add_option("--max-edge", c->predict_args.max_edge, "subdivide faces")
        ->check(CLI::PositiveNumber);
    c->predict
        ->add_option("--estimator", c->predict_args.estimator, "shooting or gathering")
        ->check(CLI::IsMember({"shooting", "gathering"}));
    c->predict->add_option(
        "--policy", c->predict_args.policy,
        "reflectance, constant:C, infinite:L, file:PATH, radiosity-driven, "
        "importance-driven:REGION");
    c->predict->add_flag("--no-clamp", c->predict_args.no_clamp,
                         "do not raise alpha to R^2+eps");
    c->predict
        ->add_option("--rays-per-patch", c->predict_args.rays, "rays for the sparse F")
        ->check(CLI::Range(1, 100000000));
    c->predict->add_option("--csv", c->predict_args.csv,
                           "write predicted variance per patch");
    AddCountOption(c->predict, "--measure", &c->predict_args.measure,
                   "also solve with this many pseudo-random paths and compare the "
                   "variances",
                   1,
                   1'000'000'000'000);

    c->chart = app.add_subcommand(
        "chart", "Error against the reference over time for estimators x policies");
    c->chart->add_option("SCENE", c->chart_args.scene, "an .obj file or builtin:NAME")
        ->required();
    c->chart->add_option("--max-edge", c->chart_args.max_edge, "subdivide faces")
        ->check(CLI::PositiveNumber);
    c->chart->add_option("--seconds", c->chart_args.seconds, "time budget per method")
        ->check(CLI::Range(0.1, 3600.0));
    c->chart->add_option("--method", c->chart_args.methods,
                         "ESTIMATOR/POLICY, repeatable: shooting (quasi-random "
                         "paths), shooting-random (pseudo-random), gathering, "
                         "gathering-area, gathering-light");
    c->chart->add_option("--region", c->chart_args.region,
                         "measure errors on this region (and gather only from it)");
    c->chart->add_option("--out", c->chart_args.out, "output folder");
    c->chart->add_option("--name", c->chart_args.name, "file name prefix");
    c->chart
        ->add_option("--reference-rays", c->chart_args.reference_rays, "rays per patch")
        ->check(CLI::Range(1, 100000000));

    c->charts = app.add_subcommand(
        "charts", "Regenerate every chart of the README (matrix, Figure 3, stability)");
    c->charts->add_option("--out", c->charts_args.out, "output folder");
    c->charts->add_option("--seconds", c->charts_args.seconds, "time budget per method")
        ->check(CLI::Range(0.1, 3600.0));
    CLI::Option* adaptive = c->charts->add_flag(
        "--adaptive", c->charts_args.adaptive_only,
        "only adaptive elements against uniform meshes (writes adaptive.md, not "
        "summary.md)");
    c->charts
        ->add_flag("--quick", c->charts_args.quick,
                   "with --adaptive: small meshes and short runs, to check the files (not "
                   "a measurement)")
        ->needs(adaptive);
    return c;
}

bool RunAnalysisCommand(const AnalysisCommands& c, int* rc) {
    if (c.reference->parsed()) {
        *rc = ReferenceCommand(c.reference_args);
    } else if (c.predict->parsed()) {
        *rc = PredictCommand(c.predict_args);
    } else if (c.chart->parsed()) {
        auto runs = Chart(c.chart_args, std::cerr);
        PrintRuns(runs, std::cout);
        *rc = 0;
    } else if (c.charts->parsed()) {
        *rc = ChartsCommand(c.charts_args);
    } else {
        return false;
    }
    return true;
}

void ResetAnalysisCommands(AnalysisCommands& c) {
    c.reference_args = ReferenceArgs{};
    c.predict_args = PredictArgs{};
    c.chart_args = ChartArgs{};
    c.charts_args = ChartsArgs{};
}

}  // namespace rad::cli
