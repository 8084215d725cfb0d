// File: scene_analysis.h
// What survival policies and variance checks are computed from, computed at most once per
// scene and shared by every solve on it: the sparse form factors of importance-driven
// survival, the coarser sparse F the variance check estimates spectral radii on, and the
// verdict of that check per policy. The offline command makes one for its one solve; the
// service keeps one beside each loaded scene, so the second solve with the same policy on
// a scene starts without casting a ray for it.
//
// Thread-safe: concurrent calls for the same item (a sparse F, the verdict on one policy)
// wait for one computation; a call whose stop token is requested while it computes throws
// rad::Error (kCancelled) and leaves the item to be computed by a later call. Verdicts
// are kept for the last kKeptVerdicts policies (a radiosity-driven policy, evaluated from
// a running estimate, is new every time).
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <stop_token>
#include <vector>

#include "engine/linear_solve.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/sparse_form_factors.h"
#include "engine/survival.h"

namespace rad {

// The received importance I - V per patch (largest channel of R), with I = V + diag(R) F
// I and V = 1 on `region`: what a particle that survives at a patch can still add to the
// region (the paper's shooting policy for a region of interest).
std::vector<double> ReceivedImportance(const Scene& scene, const SparseRows& f,
                                       std::span<const uint32_t> region,
                                       std::stop_token stop = {});

class SceneAnalysis {
  public:
    // `max_bytes` bounds each sparse F (FormFactorOptions::max_bytes).
    SceneAnalysis(const Scene& scene, const RayCaster& caster,
                  size_t max_bytes = size_t(4) << 30);
    SceneAnalysis(const SceneAnalysis&) = delete;
    SceneAnalysis& operator=(const SceneAnalysis&) = delete;

    const Scene& scene() const { return scene_; }

    // Rays per patch of the form factors importance-driven survival solves with: about 4
    // million rays in all, 16 to 1024 per patch (a coarse F is enough to place survival).
    static uint32_t PolicyRaysPerPatch(size_t patches);
    const SparseRows& PolicyFormFactors(std::stop_token stop = {});

    // The form factors of the closed-form predictions: 4096 rays per patch (the default
    // FormFactorOptions), finer than the policies' since a variance is a sum over F.
    const SparseRows& PredictionFormFactors(std::stop_token stop = {});
    // The reference solution B = E + R F B on those (what predictions take b from).
    const ReferenceSolution& Reference(std::stop_token stop = {});

    // ReceivedImportance on PolicyFormFactors.
    std::vector<double> ReceivedImportance(std::span<const uint32_t> region,
                                           std::stop_token stop = {});

    // What CheckVariance says of `policy`, from the per-patch bounds when they settle it
    // (no ray cast) and otherwise from spectral radii on a sparse F of 16 to 256 rays per
    // patch, built once per scene; the verdict is kept per policy (its alphas). The radii
    // run in a task arena of `threads` (0 = all), the share of the solve that asks.
    static constexpr size_t kKeptVerdicts = 64;
    VarianceCheck CheckVariance(const SurvivalPolicy& policy, std::stop_token stop = {},
                                int threads = 0);
    // The verdict kept for `policy`, if any (no computation).
    std::optional<VarianceCheck> KnownVariance(const SurvivalPolicy& policy) const;

    // Bytes held by what has been computed so far.
    size_t MemoryBytes() const;

  private:
    const SparseRows& FormFactorsOnce(std::unique_ptr<SparseRows>* slot,
                                      std::timed_mutex* mu, uint32_t rays_per_patch,
                                      std::stop_token stop);

    const Scene& scene_;
    const RayCaster& caster_;
    const size_t max_bytes_;
    // Each held while its F is built; waited for with the caller's stop token in view.
    std::timed_mutex policy_f_mu_, check_f_mu_, prediction_f_mu_, reference_mu_;
    std::unique_ptr<SparseRows> policy_f_, check_f_, prediction_f_;
    std::unique_ptr<ReferenceSolution> reference_;
    // A verdict being computed or kept, by policy; `order` the keys oldest first.
    using Verdict = std::shared_future<VarianceCheck>;
    mutable std::mutex mu_;  // the pointers above once built, the verdicts, the sizes
    std::map<std::vector<float>, Verdict> checks_;
    std::deque<std::vector<float>> order_;
    size_t bytes_ = 0;
};

}  // namespace rad
