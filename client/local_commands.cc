#include "client/local_commands.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <cstdio>
#include <iostream>

#include "engine/bench.h"
#include "engine/error.h"
#include "engine/linear_solve.h"
#include "engine/obj_loader.h"
#include "engine/output.h"
#include "engine/ray_caster.h"
#include "engine/region.h"
#include "engine/solver.h"
#include "engine/sparse_form_factors.h"
#include "engine/survival.h"

namespace rad::cli {


namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

std::string Human(double v) {
    char buf[32];
    if (v >= 1e9) std::snprintf(buf, sizeof buf, "%.2fG", v / 1e9);
    else if (v >= 1e6) std::snprintf(buf, sizeof buf, "%.2fM", v / 1e6);
    else if (v >= 1e3) std::snprintf(buf, sizeof buf, "%.1fk", v / 1e3);
    else std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
}

void Warn(const std::string& message) { std::cerr << "radiosity: warning: " << message << "\n"; }

rad::Scene LoadWithWarnings(const std::string& spec, double max_edge) {
    rad::BuildOptions build;
    build.max_edge = max_edge;
    rad::Scene scene = rad::LoadScene(spec, build);
    for (const auto& w : scene.warnings()) Warn(scene.name() + ": " + w);
    return scene;
}

void AddSolveFlags(CLI::App* solve, SolveArgs* s, bool with_outputs) {
    solve->add_option("--estimator", s->estimator, "shooting or gathering")
        ->check(CLI::IsMember({"shooting", "gathering"}));
    solve->add_option("--starts", s->starts,
                      "gathering: paths per patch equal (uniform) or about proportional to area")
        ->check(CLI::IsMember({"uniform", "area"}));
    solve->add_option("--policy", s->policy,
                      "survival: reflectance, constant:C, infinite:L, file:PATH, "
                      "radiosity-driven[:RESULT.csv] or importance-driven:REGION");
    solve->add_flag("--no-clamp", s->no_clamp, "do not raise alpha to R^2 + eps (experiments)");
    solve->add_option("--transition", s->transition, "discrete or continuous")
        ->check(CLI::IsMember({"discrete", "continuous"}));
    solve->add_option("--paths", s->paths, "number of paths")->check(CLI::Range(1.0, 1e13));
    solve->add_option("--seed", s->seed, "random seed");
    solve->add_option("--threads", s->threads, "worker threads (default: all cores)")
        ->check(CLI::Range(1, 1024));
    solve->add_option("--max-edge", s->max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);
    solve->add_option("--region", s->region,
                      "region of interest (patches:LIST, faces:LIST, material:A+B): gathering "
                      "starts only there; the summary reports its error");
    if (with_outputs) {
        solve->add_option("--csv", s->csv, "write per-patch results here");
        solve->add_option("--png", s->png, "write a picture of the solution here");
    }
}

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
    std::string variance_note = "ok";
    auto check_policy = [&] {
        const rad::SurvivalPolicy& p = solver.policy();
        for (const auto& w : p.Warnings()) Warn(w);
        if (p.clamped_patches > 0) {
            std::cerr << "radiosity: note: the clamp alpha >= R^2 + " << rad::kClampEpsilon
                      << " raised alpha on " << p.clamped_patches << " patch(es)\n";
        }
        rad::VarianceCheck check = rad::CheckVariance(scene, *caster, p);
        for (const auto& w : check.Warnings()) Warn(w);
        const char* verdict = !check.variance_exists() ? "INFINITE (reported variance meaningless)"
                              : !check.variance_estimate_reliable() ? "UNRELIABLE"
                                                                    : "ok";
        char buf[200];
        std::snprintf(buf, sizeof buf, "%s (rho %.4g, fourth-moment rho %.4g, %s)", verdict,
                      check.rho, check.rho_fourth, check.estimated ? "estimated" : "bounds");
        variance_note = buf;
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

    const rad::WalkStats& st = solver.stats();
    std::printf(
        "scene %s: %zu patches from %zu faces, %zu emitters\n"
        "estimator %s, transition %s, policy %s\n"
        "paths %llu, rays %llu, mean path length %.4f rays, escaped rays %llu (%.3g), "
        "back-face hits %llu, truncated paths %llu\n"
        "(R^2/alpha)_ave %.4f, relative standard error %.4g, variance %s\n"
        "wall time %.3f s (walks), %.3f s (total), %s rays/s\n",
        scene.name().c_str(), scene.num_patches(), scene.num_faces(), scene.emitters().size(),
        a.estimator.c_str(), a.transition.c_str(), solver.policy().description.c_str(),
        (unsigned long long)st.paths, (unsigned long long)st.rays, st.mean_path_length(),
        (unsigned long long)st.escaped, st.rays ? double(st.escaped) / st.rays : 0.0,
        (unsigned long long)st.back_faces, (unsigned long long)st.truncated,
        solver.policy().ratio_ave, solver.RelativeStandardError(), variance_note.c_str(), wall,
        Seconds(t_start),
        Human(st.rays / std::max(wall, 1e-9)).c_str());
    if (solver.policy().biased()) Warn("the reported B is biased low by the length cap");
    if (region) {
        std::printf("region %s: %zu patches, relative standard error %.4g\n", a.region.c_str(),
                    region->patches.size(), solver.RelativeStandardError(region->patches));
    }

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
