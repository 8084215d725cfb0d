// File: elements.h
// Adaptive elements (README.md, "Adaptive elements"): a hierarchy of elements over every
// patch, refined while a shooting solve runs, on which the walks' hits are scored instead
// of on the patches.
//
// Geometry. Each patch (a convex polygon) gets a frame in its plane: the side of its
// smallest bounding rectangle and the normal. The rectangle is cut into a grid of top
// cells no longer than the initial edge; every cell is the root of a quadtree. An element
// is a quadtree cell clipped to its patch, so its shape is a convex polygon, and a point
// of the patch lies in exactly one leaf. Cells are addressed on an integer lattice of
// 2^kLatticeBits units per top cell, so that locating a point, finding neighbours and
// naming vertices are exact integer operations.
//
// Transport and scoring. The walk is the continuous one (a ray leaves from the point it
// hit, with a cosine direction): it never looks at the elements, which only bin its
// hits. A hit of patch i at x scores w R_i, the power it deposits, to the leaf that
// contains x and to that leaf's quadrant of x; a leaf's mean is that power per path over
// its area. So, for the mesh as it stands, the mean of a leaf e is an unbiased estimate
// of (1/A_e) of the integral over e of b(x) = B(x) - E, the reflected radiosity of the
// continuous radiosity equation on the scene's own geometry (not of a discrete system).
//
// Statistics kept ahead of a split. Every leaf keeps the sums of its own score and of its
// four quadrants' (the children it would have), each since it was made; when it splits,
// the children start from the quadrants' sums, so they begin with every sample that
// landed in them since their parent was made. The leaf's own sums (since the parent was
// made) are what the leaf reports. Each sum has its own start (the refinement pass that
// made its element), and its mean and variance are over the paths played since then
// (Accumulator::Estimate with a PathMark), so every one is an exact sample statistic.
//
// Refinement criterion (Refine): a leaf splits when its quadrants' means differ from their
// area-weighted mean (or, with Gain::kSmooth, from the smooth picture shown over them) more
// than their standard errors explain (a chi-square test at false-split odds 1e-3 per test),
// in order of the squared L2 error of the picture the split removes, estimated without the
// noise's share; leaves at the smallest size that still test as varying are marked
// discontinuous (an edge, typically a shadow's, that the mesh cannot resolve).
//
// Checkpoints (checkpoint.h, README.md "Checkpoints"): a mesh is saved as the options it
// was made with and the elements in the order they were made; restoring builds the top
// cells from the scene again and replays the splits in that order, so that every element,
// its clipped areas included, is the saved one, bit for bit.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "engine/accumulator.h"
#include "engine/patch_result.h"
#include "engine/scene.h"
#include "engine/vec.h"

namespace rad {

class CheckpointReader;
class CheckpointWriter;

struct AdaptiveOptions {
    bool enabled = false;
    // Leaves at most (the patch budget); splits that would pass it are not made.
    size_t max_elements = 10'000;
    // An element is not split below this edge (scene units); 0 = 1/256 of the scene's
    // diagonal.
    double min_edge = 0;
    // Top cells' largest edge (scene units); 0 = half of each patch's shorter side, so
    // that top cells are close to square and every patch starts with 2 x 2 at least.
    double initial_edge = 0;
    // Stops splitting once the estimated error of the picture's discretization is below
    // half of this relative L2 error (the other half is left to the noise); 0 = no target.
    double target_error = 0;
    // Paths before the first refinement pass; passes follow at twice the paths of the
    // one before. A multiple of kBlockPaths.
    uint64_t first_pass_paths = 16 * kBlockPaths;
    // What a split is measured against: the smooth picture shown now (the quadrants'
    // means against the interpolated B over them), or the leaf's flat value (their
    // spread about their mean). README.md, "Adaptive elements", compares the two.
    enum class Gain { kSmooth, kFlat };
    Gain gain = Gain::kFlat;
    // The odds that the test splits a leaf whose quadrants agree with what it compares
    // them with, per leaf and pass, in (0, 0.5].
    double split_odds = 1e-3;
    // Tests only: split every leaf that is not at the smallest size at every pass,
    // whatever its estimate, so that the splits do not depend on the samples.
    bool split_all = false;
};

inline constexpr int kLatticeBits = 16;
// Accumulator slots per element: its own sums, then its four quadrants'.
inline constexpr uint32_t kSlotsPerElement = 5;

// One element of the hierarchy, in the order elements were made (a parent before its
// children, the four children of a split together, in quadrant order).
struct Element {
    static constexpr uint32_t kNone = ~0u;
    uint32_t patch = 0;
    uint32_t parent = kNone;       // kNone for a top cell
    uint32_t first_child = kNone;  // kNone for a leaf
    uint32_t level = 0;            // 0 for a top cell
    uint32_t i0 = 0, j0 = 0;       // lattice corner; the cell's side is 2^(bits - level)
    double area = 0;               // of the cell clipped to the patch
    std::array<double, 4> quadrant_area{};  // of its four quadrants, clipped
    uint32_t pass = 0;           // the refinement pass that made it (0 = at the start)
    bool discontinuous = false;  // at the smallest size, still varying (flat in pictures)
    bool empty() const { return area <= 0; }
    bool leaf() const { return first_child == kNone; }
    uint32_t side() const { return uint32_t(1) << (kLatticeBits - level); }
};

// Where a point lies: its leaf and that leaf's quadrant (0..3: bit 0 the upper half in
// the frame's first axis, bit 1 in the second).
struct ElementHit {
    uint32_t leaf = 0;
    uint32_t quadrant = 0;
};

// The smooth picture of a solve on the elements: per leaf, the radiosity at its cell's
// four corners (in quadrant order: (0,0), (1,0), (0,1), (1,1)), interpolated bilinearly
// inside the cell. Corners are shared vertices. Each starts at the area-weighted mean of
// the leaves around it; then kSmoothSweeps sweeps move them so that the picture's mean
// over each leaf comes closer to the leaf's estimate, as far as the estimate's noise
// allows (README.md, "Smooth output"). A vertex that lies inside a larger leaf's edge
// takes that edge's linear value, so that the function has no cracks; a discontinuous
// leaf keeps its own value at its corners.
inline constexpr int kSmoothSweeps = 4;
struct SmoothField {
    std::vector<std::array<RgbD, 4>> corners;  // per element (unused but for leaves)
};

class ElementMesh {
  public:
    // Builds the top cells of every patch. Throws rad::Error for options out of range.
    ElementMesh(const Scene& scene, const AdaptiveOptions& options);

    const Scene& scene() const { return scene_; }
    const AdaptiveOptions& options() const { return options_; }
    size_t size() const { return elements_.size(); }
    const Element& element(size_t e) const { return elements_[e]; }
    // Non-empty leaves, in element order.
    std::vector<uint32_t> Leaves() const;
    size_t num_leaves() const { return num_leaves_; }
    // Refinement passes made so far, and the path count at each (passes()[0] = 0: the
    // start).
    const std::vector<uint64_t>& passes() const { return pass_paths_; }
    // Accumulator slots the walks score into: kSlotsPerElement per element.
    size_t num_slots() const { return elements_.size() * kSlotsPerElement; }

    // The leaf and quadrant of a point x of `patch` (a hit of it). A point a rounding
    // error outside the patch goes to a neighbouring element, never outside.
    [[gnu::always_inline]] ElementHit Locate(uint32_t patch, const Vec3& x) const {
        const Locator& f = locators_[patch];
        const Vec3 d = x - f.origin;
        const int64_t i = std::clamp<int64_t>(int64_t(Dot(d, f.axis_u) * f.scale_u), 0,
                                              (int64_t(f.nx) << kLatticeBits) - 1);
        const int64_t j = std::clamp<int64_t>(int64_t(Dot(d, f.axis_v) * f.scale_v), 0,
                                              (int64_t(f.ny) << kLatticeBits) - 1);
        return Descend(f, uint32_t(i), uint32_t(j));
    }
    ElementHit LocateLattice(uint32_t patch, uint32_t i, uint32_t j) const {
        return Descend(locators_[patch], i, j);
    }
    // The slots a hit scores to.
    static uint32_t OwnSlot(uint32_t e) { return e * kSlotsPerElement; }
    static uint32_t QuadrantSlot(uint32_t e, uint32_t q) {
        return e * kSlotsPerElement + 1 + q;
    }

    // Estimates of b on element e from its own sums (what a leaf reports): mean power
    // per path over its area, and the variance of that mean. Over the paths since its
    // parent was made.
    PatchEstimate Estimate(const Accumulator& acc, uint32_t e) const;
    // The same for quadrant q of element e (over the paths since e was made).
    PatchEstimate QuadrantEstimate(const Accumulator& acc, uint32_t e, uint32_t q) const;
    // B = E + b on every element (leaves and, frozen at their split, inner ones).
    std::vector<PatchResult> Results(const Accumulator& acc) const;
    // Per patch: the area-weighted mean of its leaves' B, and the variance of that mean
    // (the leaves taken as independent); for one patch, or for all.
    PatchResult PatchResultOf(const Accumulator& acc, uint32_t patch) const;
    std::vector<PatchResult> PatchResults(const Accumulator& acc) const;
    // sqrt(sum A Var B / sum A |B|^2) over the non-empty leaves of `patches`.
    double RelativeError(const Accumulator& acc, std::span<const uint32_t> patches) const;

    // A refinement pass at `paths` played (the accumulator must have no open block):
    // splits leaves by the criterion above, grows `acc` for the new elements and moves
    // the split leaves' quadrant sums into their children. Returns the splits made.
    size_t Refine(Accumulator* acc, uint64_t paths);

    // Geometry of element e: its cell clipped to the patch, counter-clockwise seen from
    // the front, in scene coordinates.
    std::vector<Vec3> Polygon(uint32_t e) const;
    // The 3D point of lattice point (i, j) of `patch`.
    Vec3 LatticePoint(uint32_t patch, double i, double j) const;

    // The smooth picture of `results` (per element, as Results gives), after `sweeps`
    // sweeps towards the leaves' means (0: the area-weighted means alone).
    SmoothField Smooth(const std::vector<PatchResult>& results,
                       int sweeps = kSmoothSweeps) const;
    // Its value at point x of `patch`.
    RgbD Evaluate(const SmoothField& field, uint32_t patch, const Vec3& x) const;
    // The leaf and its bilinear weights' arguments (s, t in [0, 1]) at x.
    RgbD EvaluateAt(const SmoothField& field, uint32_t leaf, double s, double t) const;

    // The leaf mesh for a file or a stream: each non-empty leaf's polygon with the vertex
    // values of `field` at its corners and the points of smaller neighbours on its edges
    // (so that the mesh has no T-junction cracks), and the leaf's own B.
    struct MeshFace {
        uint32_t element = 0;
        std::vector<Vec3> points;
        std::vector<RgbD> values;  // smooth B at each point
        RgbD radiosity;            // the leaf's own B
    };
    std::vector<MeshFace> LeafMesh(const std::vector<PatchResult>& results,
                                   const SmoothField& field) const;

    // Approximate resident bytes (elements, nodes, locators).
    size_t MemoryBytes() const;

    // Checkpoints. The options a mesh is made with, for a solver to build it again.
    static void WriteOptions(CheckpointWriter& out, const AdaptiveOptions& options);
    static AdaptiveOptions ReadOptions(CheckpointReader& in);
    // The mesh's state: every element as it was made (patch, parent, level, lattice
    // cell, pass, discontinuous flag) and the refinement passes with their path marks.
    void Save(CheckpointWriter& out) const;
    // On a mesh just built from the same scene and options (no pass made yet): makes the
    // saved splits again, in order, and takes the passes. An element that is not what
    // its split makes, or a split this mesh could not make, is a corrupt file (throws
    // through the reader, naming it).
    void Restore(CheckpointReader& in);
    // After the accumulator is restored: its slots are this mesh's and every pass's path
    // mark lies within its counts (Estimate subtracts them).
    void CheckRestored(const Accumulator& acc, CheckpointReader& in) const;

  private:
    struct Frame {
        Vec3 origin, axis_u, axis_v;  // lattice (i, j) = (u, v) * scale
        float scale_u = 0, scale_v = 0;  // lattice units per scene unit
        double cell_u = 0, cell_v = 0;   // top cell sides, scene units
        uint32_t nx = 1, ny = 1, first_top = 0;
        std::vector<std::array<double, 2>> outline;  // the patch in lattice coordinates
    };
    // What Locate reads of a patch's frame, in one cache line.
    struct alignas(64) Locator {
        Vec3 origin, axis_u, axis_v;
        float scale_u = 0, scale_v = 0;
        uint32_t nx = 1, ny = 1, first_top = 0;
    };
    // What Locate reads per element: 12 bytes.
    struct Node {
        uint32_t first_child = Element::kNone;
        uint32_t alias = 0;  // itself, or for an empty element a non-empty sibling
        std::array<uint8_t, 4> quadrant_alias{0, 1, 2, 3};  // empty quadrant -> another
    };

    [[gnu::always_inline]] ElementHit Descend(const Locator& f, uint32_t i,
                                              uint32_t j) const {
        uint32_t e =
            nodes_[top_[f.first_top + (j >> kLatticeBits) * f.nx + (i >> kLatticeBits)]].alias;
        int shift = kLatticeBits - 1;
        for (;;) {
            const Node& n = nodes_[e];
            const uint32_t q = ((i >> shift) & 1) | (((j >> shift) & 1) << 1);
            if (n.first_child == Element::kNone) return {e, n.quadrant_alias[q]};
            e = nodes_[n.first_child + q].alias;
            --shift;
        }
    }
    uint32_t AddElement(uint32_t patch, uint32_t parent, uint32_t level, uint32_t i0,
                        uint32_t j0, uint32_t pass);
    double ClippedArea(uint32_t patch, uint32_t level, uint32_t i0, uint32_t j0) const;
    std::vector<std::array<double, 2>> ClippedCell(uint32_t patch, uint32_t level,
                                                   uint32_t i0, uint32_t j0) const;
    void Split(uint32_t e, uint32_t pass);
    // The deepest element (empty ones too) whose cell holds lattice point (i, j).
    uint32_t Deepest(uint32_t patch, uint32_t i, uint32_t j) const;
    // The lattice positions strictly inside one edge of leaf e where smaller non-empty
    // neighbours have corners, in increasing order: the edge along `axis` (0: the frame's
    // first) on its low or `high` side.
    std::vector<uint32_t> EdgePoints(uint32_t e, int axis, bool high) const;
    double MinEdgeLattice(uint32_t patch) const;
    // B and its variance on element e: a leaf's estimate, or its children's combined.
    PatchResult SubtreeResult(const Accumulator& acc, uint32_t e) const;

    const Scene& scene_;
    AdaptiveOptions options_;
    std::vector<Frame> frames_;
    std::vector<Locator> locators_;  // per patch, from frames_
    std::vector<uint32_t> top_;  // per top cell of every patch: its element (or alias)
    std::vector<Element> elements_;
    std::vector<Node> nodes_;
    std::vector<uint64_t> pass_paths_{0};
    std::vector<Accumulator::PathMark> pass_marks_{Accumulator::PathMark{}};
    size_t num_leaves_ = 0;
    double min_edge_ = 0;
    std::array<double, 5> chi_square_{};  // the test's thresholds by degrees of freedom
};

}  // namespace rad
