// File: sparse_form_factors.h
// Form factors estimated by ray casting and stored as sparse rows: what the deterministic
// solvers (linear_solve.h), the predictions (variance_prediction.h) and importance-driven
// survival work on instead of random walks.
//
// Row i of F holds the fraction of K cosine rays from uniform points of patch i whose
// first hit is the front of patch j; rays that escape or hit a back face are the row's
// deficit. Columns of small emitters are estimated from point pairs instead (far more
// accurate for a small light, which cosine rays rarely find). Only the entries a ray
// found are stored, so memory is at most N x min(N, K) and usually far less: no dense
// N x N matrix is ever formed.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <stop_token>
#include <vector>

#include "engine/ray_caster.h"
#include "engine/scene.h"

namespace rad {

struct SparseRows {
    std::vector<uint64_t> row_begin;  // N + 1 offsets into col/value
    std::vector<uint32_t> col;
    std::vector<float> value;
    size_t rows() const { return row_begin.empty() ? 0 : row_begin.size() - 1; }
    size_t nonzeros() const { return col.size(); }
    size_t MemoryBytes() const {
        return row_begin.size() * sizeof(uint64_t) +
               col.size() * (sizeof(uint32_t) + sizeof(float));
    }
    // y = F x
    void Multiply(std::span<const double> x, std::span<double> y) const;
};

struct FormFactorOptions {
    uint32_t rays_per_patch = 4096;
    uint64_t seed = 0x5eed;
    // Refuse when the worst case N * min(N, K) entries would need more than this.
    size_t max_bytes = size_t(4) << 30;
    // Form factors to emitters from sampled point pairs rather than the K rays, where the
    // emitters cover under a tenth of the scene (see EstimateFormFactors).
    bool sample_emitters = true;
};

// Casts K rays from every patch (in parallel; deterministic for a given seed and K).
// Throws rad::Error: kResourceExhausted past options.max_bytes, kCancelled when `stop` is
// requested (polled before every patch).
SparseRows EstimateFormFactors(const Scene& scene, const RayCaster& caster,
                               const FormFactorOptions& options,
                               std::stop_token stop = {});

}  // namespace rad
