#include "client/local_commands.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <cstdio>
#include <iostream>

#include "client/summary.h"
#include "engine/bench.h"
#include "engine/error.h"
#include "engine/form_factors.h"
#include "engine/obj_loader.h"
#include "engine/output.h"
#include "engine/ray_caster.h"
#include "engine/region.h"
#include "engine/solver.h"
#include "engine/survival.h"

namespace rad::cli {


namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

int Solve(const SolveArgs& a) {
    const auto t_start = Clock::now();
    rad::Scene scene = LoadWithWarnings(a.scene, a.max_edge);
    rad::WalkOptions wo;
    wo.estimator = a.estimator == "gathering" ? rad::Estimator::kGathering
                                              : rad::Estimator::kShooting;
    wo.starts = a.starts == "area" ? rad::Starts::kArea : rad::Starts::kUniform;
    wo.transition = a.transition == "continuous" ? rad::Transition::kContinuous
                                                 : rad::Transition::kDiscrete;
    wo.seed = a.seed;
    std::optional<rad::Region> region;
    if (!a.region.empty()) {
        region = rad::ParseRegion(scene, a.region);
        if (wo.estimator == rad::Estimator::kGathering) wo.start_patches = region->patches;
    }
    auto caster = rad::MakeEmbreeRayCaster(scene);

    // Adaptive policies need what they are computed from: importance-driven a sparse F (a
    // coarse one is enough), radiosity-driven without a file a coarse solution, which a
    // pilot of a tenth of the paths (shooting, alpha = R) provides; its samples pool.
    const rad::PolicySpec spec = rad::PolicySpec::Parse(a.policy);
    rad::SparseRows coarse_f;
    rad::PolicyContext ctx;
    if (spec.needs_form_factors()) {
        rad::FormFactorOptions fo;
        fo.rays_per_patch = uint32_t(std::clamp<double>(4e6 / scene.num_patches(), 16, 1024));
        coarse_f = rad::EstimateFormFactors(scene, *caster, fo);
        ctx.form_factors = &coarse_f;
    }
    const bool pilot = spec.needs_estimate();
    const uint64_t pilot_paths =
        pilot ? std::min(a.paths, std::max<uint64_t>(rad::kBlockPaths, a.paths / 10)) : 0;
    rad::WalkOptions first = wo;
    if (pilot) first.estimator = rad::Estimator::kShooting;
    rad::SurvivalPolicy policy =
        pilot ? rad::MakeSurvivalPolicy(scene, rad::PolicySpec::Parse("reflectance"), true)
              : rad::MakeSurvivalPolicy(scene, spec, !a.no_clamp, ctx);
    rad::Solver solver(scene, *caster, first, std::move(policy));

    // Say loudly when the policy's variance, or the estimate of it, does not exist.
    rad::VarianceVerdict verdict;
    auto check_policy = [&] {
        const rad::SurvivalPolicy& p = solver.policy();
        for (const auto& w : p.Warnings()) Warn(w);
        if (p.clamped_patches > 0) {
            std::cerr << "radiosity: note: the clamp alpha >= R^2 + " << rad::kClampEpsilon
                      << " raised alpha on " << p.clamped_patches << " patch(es)\n";
        }
        rad::VarianceCheck check = rad::CheckVariance(scene, *caster, p);
        for (const auto& w : check.Warnings()) Warn(w);
        verdict.pending = false;
        verdict.rho = check.rho;
        verdict.rho_fourth = check.rho_fourth;
        verdict.estimated = check.estimated;
        // Its warnings were just printed; the summary only states the verdict.
        verdict.unreliable =
            !check.variance_exists() || !check.variance_estimate_reliable();
    };
    if (!pilot) check_policy();
    if (wo.estimator == rad::Estimator::kGathering && a.paths < solver.walker().sweep_paths()) {
        throw rad::Error(rad::ErrorCode::kInvalidArgument,
                         "gathering with --starts " + a.starts + " on this scene needs at least " +
                             std::to_string(solver.walker().sweep_paths()) +
                             " paths (--paths), so that every patch gets a path");
    }

    const bool tty = isatty(STDERR_FILENO);
    const auto t0 = Clock::now();
    double last_report = 0;
    bool reported = false;
    auto progress = [&](uint64_t done) {
        double t = Seconds(t0);
        if (t < last_report + 1.0) return;
        last_report = t;
        reported = true;
        std::fprintf(stderr, "%spaths %s/%s  rays %s  %s rays/s  elapsed %.1f s%s",
                     tty ? "\r" : "", Human(double(done)).c_str(),
                     Human(double(a.paths)).c_str(), Human(double(solver.stats().rays)).c_str(),
                     Human(solver.stats().rays / t).c_str(), t, tty ? "" : "\n");
    };
    if (pilot) {
        solver.RunBatch(pilot_paths, {}, progress);
        std::vector<rad::RgbD> coarse = solver.ReflectedEstimate();
        ctx.reflected = &coarse;
        solver.SetWalkOptions(wo);
        solver.SetPolicy(rad::MakeSurvivalPolicy(scene, spec, !a.no_clamp, ctx));
        std::cerr << "radiosity: note: " << pilot_paths
                  << " pilot paths (shooting, alpha = R) gave the coarse solution for "
                  << spec.text << "; their samples are kept\n";
        check_policy();
    }
    solver.RunBatch(a.paths - solver.paths_done(), {}, progress);
    const double wall = Seconds(t0);
    if (reported && tty) std::fputc('\n', stderr);

    // What the summary presents, as the progressive-solve core will report it.
    const rad::WalkStats& st = solver.stats();
    rad::SolveProgress done;
    done.paths = st.paths;
    done.rays = st.rays;
    done.escaped_rays = st.escaped;
    done.back_face_hits = st.back_faces;
    done.truncated_paths = st.truncated;
    done.mean_path_length = st.mean_path_length();
    done.relative_error = solver.RelativeStandardError();
    if (region) {
        done.region = a.region;
        done.region_patches = region->patches.size();
        done.region_relative_error = solver.RelativeStandardError(region->patches);
    }
    done.policy = solver.policy().description;
    done.ratio_ave = solver.policy().ratio_ave;
    done.biased = solver.policy().biased();
    done.walk = wo;
    done.walk.start_patches.clear();
    done.variance = verdict;
    done.elapsed_seconds = wall;
    PrintSummary(stdout,
                 SceneLine{scene.name(), scene.num_patches(), scene.num_faces(),
                           scene.emitters().size()},
                 done, Seconds(t_start));

    auto results = solver.Results();
    if (!a.csv.empty()) rad::WriteCsvFile(a.csv, scene, results);
    if (!a.png.empty()) rad::WritePng(a.png, scene, *caster, results);
    return 0;
}

int Bench(const BenchArgs& a) {
    rad::Scene scene = LoadWithWarnings(a.scene, a.max_edge);
    auto caster = rad::MakeEmbreeRayCaster(scene);
    rad::BenchOptions bo;
    bo.rays = a.rays;
    bo.repetitions = a.repetitions;
    auto rows = rad::RunBenchmark(scene, *caster, bo);
    std::printf("scene %s: %zu patches, %zu triangles; the walk keeps %d path%s in flight "
                "per thread\n",
                scene.name().c_str(), scene.num_patches(), scene.triangles().size(),
                rows.empty() ? 0 : rows[0].walk_lanes,
                !rows.empty() && rows[0].walk_lanes == 1 ? "" : "s");
    std::printf("%8s %16s %16s %12s\n", "threads", "raw rays/s", "walk rays/s", "walk/raw");
    for (const auto& r : rows) {
        std::printf("%8d %16.0f %16.0f %12.3f\n", r.threads, r.raw_rays_per_second,
                    r.walk_rays_per_second, r.walk_rays_per_second / r.raw_rays_per_second);
    }
    if (rows.size() == 2) {
        double raw_scaling = rows[1].raw_rays_per_second / rows[0].raw_rays_per_second;
        double walk_scaling = rows[1].walk_rays_per_second / rows[0].walk_rays_per_second;
        std::printf("2-thread scaling: raw %.3f, walk %.3f, walk/raw %.3f\n", raw_scaling,
                    walk_scaling, walk_scaling / raw_scaling);
        std::printf("bench: raw_1t=%.0f walk_1t=%.0f raw_2t=%.0f walk_2t=%.0f\n",
                    rows[0].raw_rays_per_second, rows[0].walk_rays_per_second,
                    rows[1].raw_rays_per_second, rows[1].walk_rays_per_second);
    }
    return 0;
}


}  // namespace rad::cli
