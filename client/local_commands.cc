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
#include "engine/obj_loader.h"
#include "engine/output.h"
#include "engine/ray_caster.h"
#include "engine/region.h"
#include "engine/progressive_solve.h"
#include "engine/scene_analysis.h"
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

rad::SolveOptions ToSolveOptions(const SolveArgs& a) {
    rad::SolveOptions o;
    o.walk.estimator =
        a.estimator == "gathering" ? rad::Estimator::kGathering : rad::Estimator::kShooting;
    o.walk.starts = a.starts == "area" ? rad::Starts::kArea : rad::Starts::kUniform;
    o.walk.transition = a.transition == "continuous" ? rad::Transition::kContinuous
                                                     : rad::Transition::kDiscrete;
    o.walk.seed = a.seed;
    o.policy = rad::PolicySpec::Parse(a.policy);
    o.clamp = !a.no_clamp;
    o.region = a.region;
    o.stopping.max_paths = a.paths;
    return o;
}

void ShowNotices(rad::ProgressiveSolve& solve) {
    for (const rad::SolveNotice& n : solve.TakeNotices()) {
        switch (n.kind) {
            case rad::SolveNotice::Kind::kWarning:
                Warn(n.text);
                break;
            case rad::SolveNotice::Kind::kNote:
                std::cerr << "radiosity: note: " << n.text << "\n";
                break;
            default:
                break;  // epochs and verdicts show in the summary
        }
    }
}

int Solve(const SolveArgs& a) {
    const auto t_start = Clock::now();
    rad::Scene scene = LoadWithWarnings(a.scene, a.max_edge);
    auto caster = rad::MakeEmbreeRayCaster(scene);
    rad::SceneAnalysis analysis(scene, *caster);
    rad::ProgressiveSolve solve(scene, *caster, analysis, ToSolveOptions(a));
    ShowNotices(solve);

    const bool tty = isatty(STDERR_FILENO);
    const auto t0 = Clock::now();
    double last_report = 0;
    bool reported = false;
    for (double t = 0; solve.StopReason(t).empty(); t = Seconds(t0)) {
        solve.RunBatch({}, t);
        ShowNotices(solve);
        t = Seconds(t0);
        if (t < last_report + 1.0) continue;
        last_report = t;
        reported = true;
        const rad::WalkStats& st = solve.solver().stats();
        std::fprintf(stderr, "%spaths %s/%s  rays %s  %s rays/s  elapsed %.1f s%s",
                     tty ? "\r" : "", Human(double(solve.paths_done())).c_str(),
                     Human(double(a.paths)).c_str(), Human(double(st.rays)).c_str(),
                     Human(st.rays / t).c_str(), t, tty ? "" : "\n");
    }
    const double wall = Seconds(t0);
    if (reported && tty) std::fputc('\n', stderr);
    solve.WaitForVerdicts();
    ShowNotices(solve);

    const rad::SolveProgress p = solve.Progress(wall);
    const rad::VarianceVerdict& v = p.variance;
    const char* verdict = v.pending               ? "pending"
                          : !v.variance_exists()  ? "INFINITE (reported variance meaningless)"
                          : !v.estimate_reliable() ? "UNRELIABLE"
                                                   : "ok";
    char variance_note[200];
    std::snprintf(variance_note, sizeof variance_note,
                  "%s (rho %.4g, fourth-moment rho %.4g, %s)", verdict, v.rho, v.rho_fourth,
                  v.estimated ? "estimated" : "bounds");
    std::printf(
        "scene %s: %zu patches from %zu faces, %zu emitters\n"
        "estimator %s, transition %s, policy %s\n"
        "paths %llu, rays %llu, mean path length %.4f rays, escaped rays %llu (%.3g), "
        "back-face hits %llu, truncated paths %llu\n"
        "(R^2/alpha)_ave %.4f, relative standard error %.4g, variance %s\n"
        "wall time %.3f s (walks), %.3f s (total), %s rays/s\n",
        scene.name().c_str(), scene.num_patches(), scene.num_faces(), scene.emitters().size(),
        a.estimator.c_str(), a.transition.c_str(), p.policy.c_str(),
        (unsigned long long)p.paths, (unsigned long long)p.rays, p.mean_path_length,
        (unsigned long long)p.escaped_rays, p.rays ? double(p.escaped_rays) / p.rays : 0.0,
        (unsigned long long)p.back_face_hits, (unsigned long long)p.truncated_paths,
        p.ratio_ave, p.relative_error, variance_note, wall, Seconds(t_start),
        Human(p.rays / std::max(wall, 1e-9)).c_str());
    if (p.biased) Warn("the reported B is biased low by the length cap");
    if (!p.region.empty()) {
        std::printf("region %s: %zu patches, relative standard error %.4g\n",
                    a.region.c_str(), p.region_patches, p.region_relative_error);
    }

    auto results = solve.Results();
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
