#include "engine/scene_analysis.h"

#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>

#include "engine/error.h"

namespace rad {

SceneAnalysis::SceneAnalysis(const Scene& scene, const RayCaster& caster,
                             size_t max_bytes)
    : scene_(scene), caster_(caster), max_bytes_(max_bytes) {}

uint32_t SceneAnalysis::PolicyRaysPerPatch(size_t patches) {
    return uint32_t(
        std::clamp<double>(4e6 / double(std::max<size_t>(1, patches)), 16, 1024));
}

namespace {

// Locks `mu`, waiting for another caller's computation, but not past `stop`.
std::unique_lock<std::timed_mutex> LockUnlessStopped(std::timed_mutex* mu,
                                                     std::stop_token stop) {
    std::unique_lock lock(*mu, std::defer_lock);
    while (!lock.try_lock_for(std::chrono::milliseconds(20))) {
        if (stop.stop_requested()) {
            throw Error(ErrorCode::kCancelled, "scene analysis: stopped while waiting");
        }
    }
    return lock;
}

}  // namespace

const SparseRows& SceneAnalysis::FormFactorsOnce(std::unique_ptr<SparseRows>* slot,
                                                 std::timed_mutex* build_mu,
                                                 uint32_t rays_per_patch,
                                                 std::stop_token stop) {
    const auto build = LockUnlessStopped(build_mu, stop);
    {
        std::lock_guard lock(mu_);
        if (*slot) return **slot;
    }
    const auto t0 = std::chrono::steady_clock::now();
    FormFactorOptions o;
    o.rays_per_patch = rays_per_patch;
    o.max_bytes = max_bytes_;
    // Throws kCancelled when stopped, leaving the slot empty.
    auto f = std::make_unique<SparseRows>(EstimateFormFactors(scene_, caster_, o, stop));
    spdlog::debug(
        "scene form factors rays_per_patch={} nonzeros={} bytes={} seconds={:.3f}",
        rays_per_patch, f->nonzeros(), f->MemoryBytes(),
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    std::lock_guard lock(mu_);
    bytes_ += f->MemoryBytes();
    *slot = std::move(f);
    return **slot;
}

const SparseRows& SceneAnalysis::PredictionFormFactors(std::stop_token stop) {
    return FormFactorsOnce(&prediction_f_, &prediction_f_mu_,
                           FormFactorOptions{}.rays_per_patch, stop);
}

const ReferenceSolution& SceneAnalysis::Reference(std::stop_token stop) {
    const auto solve = LockUnlessStopped(&reference_mu_, stop);
    {
        std::lock_guard lock(mu_);
        if (reference_) return *reference_;
    }
    const SparseRows& f = PredictionFormFactors(stop);
    auto reference =
        std::make_unique<ReferenceSolution>(SolveReference(scene_, f, 1e-12, stop));
    std::lock_guard lock(mu_);
    bytes_ += reference->radiosity.size() * sizeof(RgbD);
    reference_ = std::move(reference);
    return *reference_;
}

const SparseRows& SceneAnalysis::PolicyFormFactors(std::stop_token stop) {
    return FormFactorsOnce(&policy_f_, &policy_f_mu_,
                           PolicyRaysPerPatch(scene_.num_patches()), stop);
}

std::vector<double> ReceivedImportance(const Scene& scene, const SparseRows& f,
                                       std::span<const uint32_t> region,
                                       std::stop_token stop) {
    const size_t n = scene.num_patches();
    std::vector<double> v(n, 0.0), r(n);
    for (uint32_t i : region) v[i] = 1;
    for (size_t i = 0; i < n; ++i) r[i] = scene.reflectance(i).MaxComponent();
    std::vector<double> importance =
        SolveNeumann(f, r, v, 1e-10, kMaxNeumannIterations, stop);
    for (size_t i = 0; i < n; ++i) importance[i] -= v[i];
    return importance;
}

std::vector<double> SceneAnalysis::ReceivedImportance(std::span<const uint32_t> region,
                                                      std::stop_token stop) {
    return rad::ReceivedImportance(scene_, PolicyFormFactors(stop), region, stop);
}

VarianceCheck SceneAnalysis::CheckVariance(const SurvivalPolicy& policy,
                                           std::stop_token stop, int threads) {
    VarianceCheck bounds = VarianceBounds(scene_, policy);
    if (bounds.variance_exists() && bounds.variance_estimate_reliable()) return bounds;
    for (;;) {
        std::promise<VarianceCheck> promise;
        Verdict verdict;
        bool mine = false;
        {
            std::lock_guard lock(mu_);
            auto it = checks_.find(policy.alpha);
            if (it == checks_.end()) {
                verdict = promise.get_future().share();
                checks_.emplace(policy.alpha, verdict);
                order_.push_back(policy.alpha);
                bytes_ += policy.alpha.size() * sizeof(float) + sizeof(VarianceCheck);
                mine = true;
            } else {
                verdict = it->second;
            }
        }
        if (!mine) {
            // Another solve computes it: wait for that, as long as this caller may.
            while (verdict.wait_for(std::chrono::milliseconds(20)) !=
                   std::future_status::ready) {
                if (stop.stop_requested()) {
                    throw Error(ErrorCode::kCancelled,
                                "variance check: stopped while waiting");
                }
            }
            try {
                return verdict.get();
            } catch (const Error& e) {
                if (e.code() != ErrorCode::kCancelled) throw;
                continue;  // the other caller was stopped; compute it here
            }
        }
        try {
            VarianceCheck check = bounds;
            tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
            arena.execute([&] {
                const SparseRows& f = FormFactorsOnce(
                    &check_f_, &check_f_mu_,
                    VarianceCheckRaysPerPatch(scene_.num_patches()), stop);
                SpectralRadii(scene_, f, policy, &check.rho, &check.rho_fourth, stop);
            });
            check.estimated = true;
            promise.set_value(check);
            std::lock_guard lock(mu_);
            while (order_.size() > kKeptVerdicts) {
                bytes_ -= order_.front().size() * sizeof(float) + sizeof(VarianceCheck);
                checks_.erase(order_.front());
                order_.pop_front();
            }
            return check;
        } catch (...) {
            // Not kept: waiters get the error, a later call computes it again.
            {
                std::lock_guard lock(mu_);
                if (checks_.erase(policy.alpha) > 0) {
                    std::erase(order_, policy.alpha);
                    bytes_ -= policy.alpha.size() * sizeof(float) + sizeof(VarianceCheck);
                }
            }
            promise.set_exception(std::current_exception());
            throw;
        }
    }
}

std::optional<VarianceCheck> SceneAnalysis::KnownVariance(
    const SurvivalPolicy& policy) const {
    std::lock_guard lock(mu_);
    auto it = checks_.find(policy.alpha);
    if (it == checks_.end() ||
        it->second.wait_for(std::chrono::seconds(0)) != std::future_status::ready) {
        return std::nullopt;
    }
    try {
        return it->second.get();
    } catch (...) {
        return std::nullopt;
    }
}

size_t SceneAnalysis::MemoryBytes() const {
    std::lock_guard lock(mu_);
    return bytes_;
}

}  // namespace rad
