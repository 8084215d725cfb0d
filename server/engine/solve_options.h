// File: solve_options.h
// What a progressive solve is asked to do and what it reports, as plain data shared by
// every front end: the offline command fills SolveOptions from its flags, the service
// from a StartSolve request, and both present a SolveProgress the same way. The solve
// itself is ProgressiveSolve (progressive_solve.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/elements.h"
#include "engine/survival.h"
#include "engine/walk.h"

namespace rad {

// When a solve stops by itself; zero fields are rules not in force.
struct StoppingRule {
    uint64_t max_paths = 0;
    double max_seconds = 0;            // running seconds (time paused does not count)
    double target_relative_error = 0;  // of SolveProgress::relative_error
    bool any() const {
        return max_paths > 0 || max_seconds > 0 || target_relative_error > 0;
    }
};

struct SolveOptions {
    // Estimator, starts, transition and seed. start_patches is filled from `region` by
    // the solve (gathering starts only there); leave it empty.
    WalkOptions walk;
    // The survival policy as parsed (PolicySpec::Parse); a file:PATH policy may be read
    // by the front end into a kArray spec so that a remote solve gets the same values.
    PolicySpec policy;
    bool clamp = true;   // alpha >= R^2 + eps (survival.h)
    std::string region;  // region of interest (region.h); empty = none
    StoppingRule stopping;
    uint64_t batch_paths = 0;  // paths per batch; 0 = automatic (ProgressiveSolve)
    // With batch_paths: each batch this many times the one before (> 1), as convergence
    // charts want samples spread evenly over log time; 0 = every batch batch_paths.
    double batch_growth = 0;
    // Adaptive elements (elements.h): shooting with continuous transitions only. Without
    // a target error of its own, refinement aims at the stopping rule's.
    AdaptiveOptions adaptive;
    // Threads the solve's side computations (the variance check's sparse F and radii) may
    // use beside its walks; 0 = all.
    int threads = 0;
    // Whether each epoch's variance check runs. Off for the ranks of an MPI solve other
    // than rank 0 (client/mpi_solve.cc), which report nothing: their checks would only
    // take cores from the walks. The verdicts then stay pending.
    bool variance_checks = true;
};

// Where the policy in force stands on the existence of its variance (CheckVariance), and
// whether an earlier epoch's samples make the pooled variance untrustworthy.
struct VarianceVerdict {
    bool pending = true;  // the check is still running; the fields below are not set yet
    double rho = 0, rho_fourth = 0;
    bool estimated = false;   // radii estimated on a sparse F, not the per-patch bounds
    bool unreliable = false;  // the reported variance cannot be trusted
    std::string warning;      // empty unless `unreliable`
    bool variance_exists() const { return rho < 1; }
    bool estimate_reliable() const { return rho_fourth < 1; }
};

// A solve's counters and summary figures at a batch boundary (no per-patch data).
struct SolveProgress {
    uint64_t batch_index = 0;  // batches played
    uint64_t paths = 0, rays = 0;
    uint64_t shadow_rays = 0;  // light sampling's, beside the walk's rays
    uint64_t escaped_rays = 0, back_face_hits = 0, truncated_paths = 0;
    double mean_path_length = 0;  // rays per path
    // The estimated relative L2 error of B (ProgressiveSolve::RelativeError), over the
    // scene and over the region of interest (0 when there is none).
    double relative_error = 0;
    double region_relative_error = 0;
    std::string region;  // the region in force, as given
    size_t region_patches = 0;
    std::string policy;         // the policy in force, e.g. "constant:0.5, clamped"
    double ratio_ave = 0;       // (R^2/alpha)_ave of the policy in force
    uint32_t policy_epoch = 0;  // 0 for the first policy, +1 for every change
    uint64_t epoch_paths = 0;   // paths played in this epoch
    bool biased = false;        // a length cap is in force: B is biased low
    WalkOptions walk;           // the walk in force (start_patches left empty)
    std::string walk_text;      // e.g. "gathering, uniform starts, discrete transitions"
    VarianceVerdict variance;
    // Adaptive elements: elements made, leaves now, refinement passes made.
    size_t elements = 0, leaves = 0;
    uint32_t refinement_passes = 0;
    double elapsed_seconds = 0;  // running time
    double eta_seconds = -1;     // to the first stopping rule that will hold; -1 unknown
    // Every ray cast, the walk's and the shadow rays.
    double rays_per_second() const {
        return elapsed_seconds > 0 ? double(rays + shadow_rays) / elapsed_seconds : 0;
    }
};

}  // namespace rad
