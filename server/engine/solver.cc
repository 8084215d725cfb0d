#include "engine/solver.h"

#include <cmath>

#include "engine/checkpoint.h"
#include "engine/error.h"

namespace rad {

Solver::Solver(const Scene& scene, const RayCaster& caster, const WalkOptions& options,
               SurvivalPolicy policy, const AdaptiveOptions& adaptive)
    : scene_(scene),
      caster_(caster),
      elements_(adaptive.enabled ? std::make_unique<ElementMesh>(scene, adaptive) : nullptr),
      walker_(std::make_unique<Walker>(scene, caster, options)),
      policy_(std::move(policy)),
      acc_(elements_ ? elements_->num_slots() : scene.num_patches()) {
    walker_->SetPolicy(policy_);
    walker_->SetElements(elements_.get());
}

size_t Solver::Refine() {
    if (!elements_) return 0;
    if (next_path_ % kBlockPaths != 0 || acc_.has_open_block()) {
        throw Error(ErrorCode::kInternal, "solver: refinement inside a block");
    }
    return elements_->Refine(&acc_, paths_done_);
}

void Solver::SetWalkOptions(const WalkOptions& options) {
    auto walker = std::make_unique<Walker>(scene_, caster_, options);
    walker->SetPolicy(policy_);
    walker->SetElements(elements_.get());
    if (walker->quasi_random() != walker_->quasi_random() && next_path_ % kBlockPaths != 0) {
        acc_.CloseOpenBlock();
        next_path_ = (next_path_ / kBlockPaths + 1) * kBlockPaths;
    }
    walker_ = std::move(walker);
}

std::vector<RgbD> Solver::ReflectedEstimate() const {
    std::vector<RgbD> b(scene_.num_patches());
    if (elements_) {
        const std::vector<PatchResult> r = elements_->PatchResults(acc_);
        for (size_t i = 0; i < b.size(); ++i) b[i] = r[i].radiosity - RgbD(scene_.emission(i));
        return b;
    }
    for (size_t i = 0; i < b.size(); ++i) b[i] = acc_.Estimate(i).mean;
    return b;
}

uint64_t Solver::RunBatch(uint64_t paths, std::stop_token stop,
                          const std::function<void(uint64_t)>& on_chunk,
                          PathShare* share) {
    uint64_t done = walker_->Run(next_path_, paths, &acc_, &stats_, stop, on_chunk, share);
    next_path_ += done;
    paths_done_ += done;
    return done;
}

void Solver::SetPolicy(SurvivalPolicy policy) {
    walker_->SetPolicy(policy);
    policy_ = std::move(policy);
    ++epoch_;
}

PatchResult Solver::Result(size_t i) const {
    if (elements_) return elements_->PatchResultOf(acc_, uint32_t(i));
    PatchEstimate e = acc_.Estimate(i);
    return {RgbD(scene_.emission(i)) + e.mean, e.variance};
}

std::vector<PatchResult> Solver::Results() const {
    if (elements_) return elements_->PatchResults(acc_);
    std::vector<PatchResult> out(scene_.num_patches());
    for (size_t i = 0; i < out.size(); ++i) out[i] = Result(i);
    return out;
}

void Solver::Save(CheckpointWriter& out) const {
    Write(out, walker_->options());
    Write(out, policy_);
    out.U32(uint32_t(epoch_));
    out.U64(paths_done_);
    out.U64(next_path_);
    out.Pod(stats_);
    if (elements_) {
        // Before the sums, whose slots are the mesh's.
        ElementMesh::WriteOptions(out, elements_->options());
        elements_->Save(out);
    }
    acc_.Save(out);
}

std::unique_ptr<Solver> Solver::Restore(const Scene& scene, const RayCaster& caster,
                                        CheckpointReader& in, bool adaptive) {
    const WalkOptions walk = ReadWalkOptions(in, scene.num_patches());
    SurvivalPolicy policy = ReadSurvivalPolicy(in, scene.num_patches());
    const int epoch = int(in.U32());
    const uint64_t paths_done = in.U64();
    const uint64_t next_path = in.U64();
    if (next_path < paths_done) in.Fail("the next path index is below the paths played");
    const WalkStats stats = in.Pod<WalkStats>();
    AdaptiveOptions elements;
    if (adaptive) elements = ElementMesh::ReadOptions(in);
    std::unique_ptr<Solver> solver;
    try {
        solver =
            std::make_unique<Solver>(scene, caster, walk, std::move(policy), elements);
    } catch (const Error& e) {
        if (e.code() != ErrorCode::kInvalidArgument) throw;
        in.Fail(e.what());  // options no solve could have been made with
    }
    solver->epoch_ = epoch;
    solver->paths_done_ = paths_done;
    solver->next_path_ = next_path;
    solver->stats_ = stats;
    if (solver->elements_) {
        solver->elements_->Restore(in);
        solver->acc_.Grow(solver->elements_->num_slots());
    }
    solver->acc_.Restore(in);
    if (solver->elements_) solver->elements_->CheckRestored(solver->acc_, in);
    return solver;
}

}  // namespace rad
