// File: displayed_error.h
// The error of the function a solve displays (issue 11's measure): the relative L2 norm
// over the surfaces of D(x) - B(x), where D is what a picture of the solve shows at x
// (the smooth interpolated radiosity of adaptive elements, ElementMesh::Smooth, or a
// patch's own B for a solve shown flat) and B a reference solved on a fine uniform mesh
// of the same surfaces (radiosity reference), sampled on a fine grid of surface points.
//
// The points: n^2 on every triangle of every patch of the reference's mesh, the centroids
// of the triangle's n x n similar sub-triangles, each standing for 1/n^2 of the
// triangle's area (a midpoint rule: exact for functions linear on the triangle).
//
// Two measures, over the non-emitting reference patches (an emitter's B is mostly its
// exactly known E, as in MeasuredError):
//   projected  sqrt( sum_j A_j |mean_j D - B_j|^2 / sum_j A_j |B_j|^2 ): the mean of D
//              over each reference patch j against the reference's B_j;
//   pointwise  sqrt( sum_k w_k |D(x_k) - R(x_k)|^2 / sum_j A_j |B_j|^2 ): each point
//              against R, the reference reconstructed linearly on each patch: B_j plus
//              the least-squares gradient of B over the patch and its neighbours on the
//              same face (their centroids).
// A reference's B_j estimates the mean of B over patch j, not B at a point. Against B_j
// itself a pointwise measure would count B's own variation inside each reference patch
// as error: a floor of the order of the reference's edge times |grad B| that even the
// exact B would show. R removes that floor to first order (it is exact for B linear over
// a patch's neighbourhood, and its mean over patch j is B_j), but smears a jump (a sharp
// shadow's edge) over the patches beside it. The projected measure has neither problem:
// it is the exact L2 error of D's projection onto the reference mesh, blind to what D
// does inside a reference patch but for its mean (so it flatters a display with jumps
// inside reference patches, as a flat one has, and needs a reference finer than the
// meshes it measures). The two agree where the reference resolves both B and D.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "engine/elements.h"
#include "engine/patch_result.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/vec.h"

namespace rad {

// Points spread over every patch of a scene (the reference's), for integrals over its
// surfaces. A patch's weights add up to its area.
struct SurfaceSamples {
    std::vector<Vec3> points;
    std::vector<uint32_t> patch;  // the sampled scene's patch of each point
    std::vector<double> weight;   // the area each point stands for
    size_t size() const { return points.size(); }
};

// n^2 points per triangle of every patch (n >= 1), as described above, patch by patch.
SurfaceSamples SampleSurfaces(const Scene& scene, uint32_t n);

// The patch of `scene` at each sample point of `sampled` (the scene the samples come
// from): found by a ray cast by `caster` (which casts `scene`) from just in front of the
// point towards it, so that a solve on another mesh of the same surfaces (grouped,
// coarser, split otherwise) can be measured at the same points. Throws rad::Error
// (kInvalidArgument) when a point has no front face of `scene` within 2e-3 of the
// diagonal: the two do not model the same surfaces.
std::vector<uint32_t> LocateSamples(const SurfaceSamples& samples, const Scene& sampled,
                                    const Scene& scene, const RayCaster& caster);

// The displayed function at the samples: the smooth picture `field` of an adaptive solve
// on `mesh` (points located on mesh.scene() by LocateSamples), or each point's patch's B
// (a solve shown flat, `results` per patch of the located scene).
std::vector<RgbD> SmoothAtSamples(const ElementMesh& mesh, const SmoothField& field,
                                  const SurfaceSamples& samples,
                                  std::span<const uint32_t> located);
std::vector<RgbD> FlatAtSamples(std::span<const PatchResult> results,
                                std::span<const uint32_t> located);

// The reference as the measures read it: B_j per patch of the sampled scene and R (above)
// at each sample point.
struct SampledReference {
    std::vector<RgbD> patch;
    std::vector<RgbD> point;
};
// Builds it from B per patch of `sampled`. Throws rad::Error when the sizes do not fit.
SampledReference SampleReference(const Scene& sampled, const SurfaceSamples& samples,
                                 std::vector<RgbD> radiosity);

struct DisplayedError {
    double projected = 0;
    double pointwise = 0;
};

// Both measures of `displayed` (per sample) against `reference`. Throws rad::Error when
// the sizes do not fit.
DisplayedError MeasureDisplayedError(const Scene& sampled, const SurfaceSamples& samples,
                                     std::span<const RgbD> displayed,
                                     const SampledReference& reference);

}  // namespace rad
