// File: tests/engine/checkpoint_bench.cc
// What checkpoints cost a solve (README.md, "Checkpoints"; issue 12's target: at most 2%
// of throughput). The same solve (same seed and path budget) is run without checkpoints
// and with one written atomically (engine/checkpoint.h) at the batch boundary every
// INTERVAL seconds, alternately, REPS times each, and the throughputs are printed side
// by side with their ratio; beside them the measured cost of one checkpoint to the
// solve's thread (the state's bytes made and handed to the writer's thread, which does
// the disk's part; in wall time, and in the thread's CPU time) over the interval, the
// share it takes of a solve that runs for long.
// The cases are uniform meshes of two sizes and an adaptive solve (its mesh grows to its
// element budget, and its checkpoints with it; its row counts leaves, not patches). The
// fingerprint is computed once per solve, as the CLI does. Not a test: the figures
// depend on the machine and its load.
//
//   checkpoint_bench [--quick] [--interval S] [--reps N] [--dir DIR]
#include <tbb/task_arena.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "engine/checkpoint.h"
#include "engine/obj_loader.h"
#include "engine/progressive_solve.h"
#include "engine/ray_caster.h"
#include "engine/scene_analysis.h"
#include "engine/solve_checkpoint.h"

namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

// The calling thread's CPU time: on a loaded machine a checkpoint's wall time is mostly
// waiting for a core, which this leaves out.
double ThreadCpuSeconds() {
    timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

struct Run {
    double seconds = 0;
    int checkpoints = 0;
    double checkpoint_seconds = 0;  // spent writing them
    double checkpoint_cpu_seconds = 0;  // of which the solve's thread ran
    size_t bytes = 0;
    size_t leaves = 0;  // adaptive: the leaf elements at the end
};

Run Solve(const rad::Scene& scene, const rad::RayCaster& caster,
          rad::SceneAnalysis& analysis, const rad::SolveOptions& o, double interval,
          const std::string& path) {
    Run r;
    rad::AsyncFileWriter writer(/*keep_spare=*/true);  // as the CLI writes them
    const auto t0 = Clock::now();
    rad::ProgressiveSolve solve(scene, caster, analysis, o);
    const rad::Fingerprint fingerprint = rad::FingerprintOf(scene, o);
    double last = 0;
    for (double t = 0; solve.StopReason(t).empty(); t = Since(t0)) {
        solve.RunBatch({}, t);
        if (interval > 0 && Since(t0) >= last + interval) {
            const auto c0 = Clock::now();
            const double cpu0 = ThreadCpuSeconds();
            std::string bytes =
                rad::OfflineCheckpointBytes(fingerprint, solve, t, writer.TakeSpare());
            r.bytes = bytes.size();
            writer.Submit(path, std::move(bytes));
            r.checkpoint_seconds += Since(c0);
            r.checkpoint_cpu_seconds += ThreadCpuSeconds() - cpu0;
            ++r.checkpoints;
            last = Since(t0);
        }
    }
    writer.Flush();  // the last one's disk time counts too
    r.seconds = Since(t0);
    if (solve.elements()) r.leaves = solve.elements()->num_leaves();
    return r;
}

}  // namespace

int main(int argc, char** argv) {
    bool quick = false;
    double interval = 2;  // the service's (state_dir.h); the CLI's default is 5
    int reps = 3;
    std::string dir = std::filesystem::temp_directory_path().string();
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--quick") {
            quick = true;
        } else if (a == "--interval" && i + 1 < argc) {
            interval = std::atof(argv[++i]);
        } else if (a == "--reps" && i + 1 < argc) {
            reps = std::max(1, std::atoi(argv[++i]));
        } else if (a == "--dir" && i + 1 < argc) {
            dir = argv[++i];
        } else {
            std::fprintf(stderr,
                         "usage: checkpoint_bench [--quick] [--interval S] "
                         "[--reps N] [--dir DIR]\n");
            return 2;
        }
    }
    struct Case {
        const char* spec;
        double max_edge;  // adaptive: the first elements' edge (0 = the default)
        uint64_t paths;
        bool adaptive = false;
    };
    std::vector<Case> cases = {{"builtin:cornell", 0.15, 20'000'000},
                               {"builtin:cornell", 0.02, 5'000'000},
                               {"builtin:cornell", 0, 10'000'000, true}};
    if (quick) {
        cases = {{"builtin:cornell", 0.15, 200'000},
                 {"builtin:cornell", 0, 200'000, true}};
        interval = 0.01;
        reps = 1;
    }
    const std::string path = dir + "/checkpoint_bench.ckpt";
    std::printf("%-24s %8s %12s %12s %8s %6s %10s %10s %10s %10s\n", "scene", "patches",
                "plain p/s", "ckpt p/s", "ratio", "ckpts", "ms/ckpt", "cpu ms", "bytes",
                "cost/intv");
    for (const Case& c : cases) {
        rad::BuildOptions build;
        build.max_edge = c.adaptive ? 0 : c.max_edge;
        const rad::Scene scene = rad::LoadScene(c.spec, build);
        auto caster = rad::MakeEmbreeRayCaster(scene);
        rad::SceneAnalysis analysis(scene, *caster);
        rad::SolveOptions o;
        o.walk.seed = 3;
        o.stopping.max_paths = c.paths;
        if (c.adaptive) {  // as `radiosity solve --adaptive` sets it up
            o.walk.transition = rad::Transition::kContinuous;
            o.adaptive.enabled = true;
            o.adaptive.initial_edge = c.max_edge;
        }
        double plain = 0, with = 0, cost = 0, cpu = 0;
        int checkpoints = 0;
        size_t bytes = 0, leaves = 0;
        for (int k = 0; k < reps; ++k) {
            // Alternately, so that a change of the machine's load falls on both.
            plain += Solve(scene, *caster, analysis, o, 0, path).seconds;
            const Run r = Solve(scene, *caster, analysis, o, interval, path);
            with += r.seconds;
            cost += r.checkpoint_seconds;
            cpu += r.checkpoint_cpu_seconds;
            checkpoints += r.checkpoints;
            bytes = r.bytes;
            leaves = r.leaves;
        }
        const double n = double(c.paths) * reps;
        const double per = checkpoints ? cost / checkpoints : 0;
        const double per_cpu = checkpoints ? cpu / checkpoints : 0;
        const std::string name =
            std::string(c.spec) +
            (c.adaptive ? " adaptive" : " e=" + std::to_string(c.max_edge).substr(0, 4));
        std::printf("%-24s %8zu %12.0f %12.0f %8.4f %6d %10.2f %10.2f %10zu %9.2f%%\n",
                    name.c_str(), c.adaptive ? leaves : scene.num_patches(), n / plain,
                    n / with, (n / with) / (n / plain), checkpoints, per * 1e3,
                    per_cpu * 1e3, bytes, 100 * per / interval);
    }
    std::printf("checkpoint_bench: interval %.3g s, %d repetitions each, alternated\n",
                interval, reps);
    std::filesystem::remove(path);
    return 0;
}
