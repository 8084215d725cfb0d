#include "client/local_commands.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>

#include "client/console.h"
#include "client/solve_group.h"
#include "client/summary.h"
#include "engine/bench.h"
#include "engine/element_output.h"
#include "engine/error.h"
#include "engine/exr_writer.h"
#include "engine/gltf_writer.h"
#include "engine/obj_loader.h"
#include "engine/output.h"
#include "engine/progressive_solve.h"
#include "engine/ray_caster.h"
#include "engine/region.h"
#include "engine/scene_analysis.h"
#include "engine/scene_grouping.h"
#include "engine/solve_checkpoint.h"
#include "engine/survival.h"

namespace rad::cli {

namespace {

using Clock = std::chrono::steady_clock;

}  // namespace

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

int Solve(const SolveArgs& a, const RemoteSolveArgs& r) {
    if (r.mpi_reduce == "owner" && (a.adaptive || !a.region.empty())) {
        ThrowInvalid(std::string("--mpi-reduce owner cannot be used with ") +
                     (a.adaptive ? "--adaptive" : "--region") +
                     ": each rank would hold only its own patches' sums, and " +
                     (a.adaptive ? "the refinement passes read every element's"
                                 : "the region's error reads the region's") +
                     "; use --mpi-reduce all (or auto)");
    }
#ifdef RADIOSITY_WITH_MPI
    if (LaunchedAsMpiRank()) return MpiSolve(a, r);
#endif
    return SolveWith(a, r, nullptr);
}

int SolveWith(const SolveArgs& a, const RemoteSolveArgs& r, SolveGroup* group) {
    const auto t_start = Clock::now();
    // Under MPI rank 0 speaks for the job: the other ranks write nothing.
    const bool speaks = !group || group->rank() == 0;
    // With --adaptive, --max-edge sizes the first elements, not the patches; the solve
    // works on the scene with coplanar neighbouring faces grouped, as the service does
    // for an adaptive solve, so that both play the same paths.
    rad::Scene loaded = LoadWithWarnings(a.scene, a.adaptive ? 0 : a.max_edge);
    std::optional<rad::Grouping> grouping;
    if (a.adaptive) {
        grouping.emplace(rad::GroupCoplanarPatches(loaded));
        if (grouping->merged_faces > 0) {
            std::cerr << "radiosity: note: adaptive elements: " << loaded.num_patches()
                      << " patches grouped into " << grouping->scene.num_patches()
                      << " (coplanar neighbours of one material)\n";
        }
    }
    const rad::Scene& scene = grouping ? grouping->scene : loaded;
    auto caster = rad::MakeEmbreeRayCaster(scene);
    rad::SceneAnalysis analysis(scene, *caster);
    rad::SolveOptions options = ToSolveOptions(a, &r);
    options.variance_checks = speaks;
    // Owner-partitioned reductions scale; all-gathered ones are for what reads every
    // patch's estimate at every boundary (the refinement passes, a region's error).
    const bool owner_reduction =
        r.mpi_reduce == "owner" ||
        (r.mpi_reduce == "auto" && !a.adaptive && a.region.empty());
    if (group) {
        auto fingerprint = rad::FingerprintOf(scene, options);
        fingerprint.emplace_back("--mpi-reduce", owner_reduction ? "owner" : "all");
        // The probes are collective: every rank plays them or none does.
        fingerprint.emplace_back("--mpi-probe", r.mpi_probe ? "given" : "not given");
        group->CheckSameLaunch(fingerprint);
        group->SetOwnerReduction(owner_reduction);
        group->SetProbing(r.mpi_probe);
    }
    // With a checkpoint that exists, the solve goes on from it: the running time too, so
    // that a time budget counts the time before. Under MPI rank 0's file is every
    // rank's: each holds the one-process state, so each restores the same one, and rank
    // 0 alone writes the checkpoints.
    std::unique_ptr<rad::ProgressiveSolve> solve_ptr;
    double before = 0;
    // The fingerprint hashes the whole scene: once, for the restore and every save.
    const rad::Fingerprint fingerprint =
        r.checkpoint.empty() ? rad::Fingerprint{} : rad::FingerprintOf(scene, options);
    std::optional<std::string> checkpoint;
    if (!r.checkpoint.empty()) {
        if (group) {
            checkpoint = group->ReadOnRankZero(r.checkpoint);
        } else if (std::filesystem::exists(r.checkpoint)) {
            checkpoint = rad::ReadWholeFile(r.checkpoint);
        }
    }
    if (checkpoint) {
        std::optional<rad::RestoredSolve> restored;
        try {
            restored.emplace(rad::RestoreOfflineCheckpoint(
                *checkpoint, r.checkpoint, fingerprint, scene, *caster, analysis, options));
        } catch (const rad::Error& e) {
            // The same bytes and options on every rank: each refuses alike.
            if (group) group->Refuse(e.what());
            throw;
        }
        solve_ptr = std::move(restored->solve);
        before = restored->running_seconds;
    } else {
        solve_ptr =
            std::make_unique<rad::ProgressiveSolve>(scene, *caster, analysis, options);
    }
    rad::ProgressiveSolve& solve = *solve_ptr;
    if (group) solve.SetShare(group->share());
    // Notices are the same on every rank (each holds the same estimate): rank 0's show.
    auto show_notices = [&] {
        if (speaks) {
            ShowNotices(solve);
        } else {
            solve.TakeNotices();
        }
    };
    show_notices();
    // The disk's part (fsync) on a thread of its own: the walks wait only for the bytes.
    std::optional<rad::AsyncFileWriter> writer;
    const bool saves = !r.checkpoint.empty() && speaks;
    if (saves) writer.emplace(/*keep_spare=*/true);
    auto save = [&](double running_seconds) {
        writer->Submit(r.checkpoint, rad::OfflineCheckpointBytes(
                                         fingerprint, solve, running_seconds,
                                         writer->TakeSpare()));
    };

    const bool tty = isatty(STDERR_FILENO);
    const auto t0 = Clock::now();
    double last_report = 0, last_save = 0;
    bool reported = false;
    // Stopping by the clock is rank 0's call, so that every rank plays the same batches.
    auto should_stop = [&](double t) {
        const bool stop = !solve.StopReason(t).empty();
        return group ? group->RankZeroSays(stop) : stop;
    };
    // A checkpoint holds the whole estimate: with the reduction by owner every rank
    // gathers it first, so all must agree (rank 0's clock) on when.
    const bool gathers = group && owner_reduction && !r.checkpoint.empty();
    for (double t = before; !should_stop(t); t = before + Seconds(t0)) {
        solve.RunBatch({}, t);
        show_notices();
        t = before + Seconds(t0);
        bool save_now = saves && t >= last_save + r.checkpoint_interval;
        if (gathers) save_now = group->RankZeroSays(save_now);
        if (save_now) {
            solve.GatherEstimate(rad::GatherTo::kFirstProcess);
            if (saves) save(t);
            last_save = t;
        }
        if (!speaks || t < last_report + 1.0) continue;
        last_report = t;
        reported = true;
        const rad::SolveProgress p = solve.Progress(t);
        std::fprintf(stderr,
                     "%spaths %s%s  rays %s  %s rays/s  rel.err %.3g  elapsed %.1f s%s",
                     tty ? "\r" : "", Human(double(p.paths)).c_str(),
                     solve.stopping().max_paths
                         ? ("/" + Human(double(solve.stopping().max_paths))).c_str()
                         : "",
                     Human(double(p.rays)).c_str(), Human(p.rays_per_second()).c_str(),
                     p.relative_error, t, tty ? "" : "\n");
    }
    const double wall = before + Seconds(t0);
    if (reported && tty) std::fputc('\n', stderr);
    // The outputs and the last checkpoint read the whole estimate, on rank 0 alone.
    solve.GatherEstimate(rad::GatherTo::kFirstProcess);
    // The end too: a solve stopped by its time budget resumes from where it stopped, and
    // one that reached its path budget is not played again.
    if (saves) {
        save(wall);
        writer->Flush();
    }
    if (group) group->GatherReport();
    if (!speaks) return 0;
    // The summary states the verdict on the policies played, so it waits for it.
    solve.WaitForVerdicts();
    ShowNotices(solve);

    PrintSummary(stdout,
                 SceneLine{scene.name(), scene.num_patches(), scene.num_faces(),
                           scene.emitters().size()},
                 solve.Progress(wall), before + Seconds(t_start));
    if (group) {
        std::fflush(stdout);  // after the summary, where a log of both shows it
        const std::string line = "radiosity: note: MPI: " + group->Report() + "\n";
        std::fputs(line.c_str(), stderr);
    }
    if (const rad::ElementMesh* mesh = solve.elements()) {
        const auto results = solve.ElementResults();
        if (!a.csv.empty()) rad::WriteElementCsvFile(a.csv, *mesh, results);
        if (!a.png.empty()) rad::WriteElementPng(a.png, *caster, *mesh, results, a.flat);
        if (!a.ply.empty()) rad::WriteElementPlyFile(a.ply, *mesh, results);
        if (!a.gltf.empty()) rad::WriteElementGltfFile(a.gltf, *mesh, results);
        if (!a.exr.empty()) {
            rad::WriteFileBytes(a.exr, rad::ElementExrBytes(*caster, *mesh, results, a.flat));
        }
        return 0;
    }
    auto results = solve.Results();
    if (!a.csv.empty()) rad::WriteCsvFile(a.csv, scene, results);
    if (!a.png.empty()) rad::WritePng(a.png, scene, *caster, results);
    if (!a.ply.empty()) rad::WritePlyFile(a.ply, scene, results);
    if (!a.gltf.empty()) rad::WriteGltfFile(a.gltf, scene, results);
    if (!a.exr.empty()) rad::WriteFileBytes(a.exr, rad::SolutionExrBytes(scene, *caster, results));
    return 0;
}

int Bench(const BenchArgs& a) {
    rad::Scene scene = LoadWithWarnings(a.scene, a.max_edge);
    auto caster = rad::MakeEmbreeRayCaster(scene);
    rad::BenchOptions bo;
    bo.rays = a.rays;
    bo.repetitions = a.repetitions;
    auto rows = rad::RunBenchmark(scene, *caster, bo);
    std::printf(
        "scene %s: %zu patches, %zu triangles; the walk keeps %d path%s in flight "
        "per thread\n",
        scene.name().c_str(), scene.num_patches(), scene.triangles().size(),
        rows.empty() ? 0 : rows[0].walk_lanes,
        !rows.empty() && rows[0].walk_lanes == 1 ? "" : "s");
    std::printf("%8s %16s %16s %16s %12s %12s\n", "threads", "raw rays/s",
                "walk rays/s", "rqmc rays/s", "walk/raw", "rqmc/raw");
    for (const auto& r : rows) {
        std::printf("%8d %16.0f %16.0f %16.0f %12.3f %12.3f\n", r.threads,
                    r.raw_rays_per_second, r.walk_rays_per_second, r.rqmc_rays_per_second,
                    r.walk_rays_per_second / r.raw_rays_per_second,
                    r.rqmc_rays_per_second / r.raw_rays_per_second);
    }
    if (rows.size() == 2) {
        double raw_scaling = rows[1].raw_rays_per_second / rows[0].raw_rays_per_second;
        double walk_scaling = rows[1].walk_rays_per_second / rows[0].walk_rays_per_second;
        std::printf("2-thread scaling: raw %.3f, walk %.3f, walk/raw %.3f\n", raw_scaling,
                    walk_scaling, walk_scaling / raw_scaling);
        std::printf(
            "bench: raw_1t=%.0f walk_1t=%.0f raw_2t=%.0f walk_2t=%.0f rqmc_1t=%.0f "
            "rqmc_2t=%.0f\n",
            rows[0].raw_rays_per_second, rows[0].walk_rays_per_second,
            rows[1].raw_rays_per_second, rows[1].walk_rays_per_second,
            rows[0].rqmc_rays_per_second, rows[1].rqmc_rays_per_second);
    }
    return 0;
}

int Compare(const CompareArgs& a) {
    rad::Scene scene = LoadWithWarnings(a.scene, a.max_edge);
    const std::vector<rad::PatchResult> result = rad::ReadCsvFile(a.result, scene);
    std::vector<rad::RgbD> reference;
    for (const rad::PatchResult& r : rad::ReadCsvFile(a.reference, scene)) {
        reference.push_back(r.radiosity);
    }
    const std::vector<uint32_t> patches = a.region.empty()
                                              ? rad::NonEmittingPatches(scene)
                                              : rad::ParseRegion(scene, a.region).patches;
    std::printf(
        "%s against %s over %zu %s: measured relative L2 error %.6g, reported %.6g\n",
        a.result.c_str(), a.reference.c_str(), patches.size(),
        a.region.empty() ? "non-emitting patches" : "region patches",
        rad::MeasuredError(scene, result, reference, patches),
        rad::RelativeError(scene, result, patches));
    return 0;
}

}  // namespace rad::cli
