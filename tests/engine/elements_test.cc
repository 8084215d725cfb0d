// Adaptive elements (engine/elements.h): the hierarchy's bookkeeping, what the leaves'
// means estimate (the element average of the continuous solution) after splits, honest
// variances, determinism with refinement on, and the smooth picture's continuity.
//
// Statistical tolerances: |z| <= 4.5 per leaf and channel (two-sided odds 6.8e-6 each;
// with at most 3,000 leaf-channels per test the false-failure odds are below 2%, and the
// fixed seeds make every run the same); pooled checks state their own.
#include "engine/elements.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <numbers>

#include "engine/builtin_scenes.h"
#include "engine/element_output.h"
#include "engine/error.h"
#include "engine/progressive_solve.h"
#include "engine/rng.h"
#include "engine/sampling.h"
#include "engine/scene_analysis.h"
#include "engine/scene_grouping.h"
#include "test_util.h"

namespace rad::testing {
namespace {

WalkOptions ContinuousShooting(uint64_t seed = 1) {
    WalkOptions w = PseudoRandomWalk();
    w.transition = Transition::kContinuous;
    w.seed = seed;
    return w;
}

// Plays `paths` paths in batches that end at the refinement passes' path counts, and
// refines there, as ProgressiveSolve does.
void PlayAdaptive(Solver* solver, uint64_t paths, uint64_t first_pass, int threads = 2) {
    tbb::task_arena arena(threads);
    arena.execute([&] {
        uint64_t next = first_pass;
        while (solver->paths_done() < paths) {
            const uint64_t stop = std::min(paths, next);
            solver->RunBatch(stop - solver->paths_done());
            if (solver->paths_done() == next) {
                solver->Refine();
                next *= 2;
            }
        }
    });
}

// An adaptive shooting solve of the Cornell box with passes from 4 blocks on, as the
// solve core runs it.
SolveOptions AdaptiveCornell(uint64_t seed, uint64_t max_paths) {
    SolveOptions o;
    o.walk = ContinuousShooting(seed);
    o.adaptive.enabled = true;
    o.adaptive.first_pass_paths = 4 * kBlockPaths;
    o.stopping.max_paths = max_paths;
    return o;
}

void RunToEnd(ProgressiveSolve* solve) {
    while (solve->StopReason(0).empty()) solve->RunBatch();
}

AdaptiveOptions SplitAll(uint64_t first_pass) {
    AdaptiveOptions a;
    a.enabled = true;
    a.split_all = true;
    a.first_pass_paths = first_pass;
    return a;
}

TEST(Elements, AreasAddUpAndEveryPointHasOneLeaf) {
    Loaded l = LoadForTest("builtin:cornell");
    AdaptiveOptions a = SplitAll(kBlockPaths);
    ElementMesh mesh(*l.scene, a);
    Accumulator acc(mesh.num_slots());
    for (int pass = 1; pass <= 3; ++pass) mesh.Refine(&acc, pass * kBlockPaths);
    ASSERT_GT(mesh.num_leaves(), 20 * l.scene->num_patches());
    EXPECT_EQ(acc.size(), mesh.num_slots());
    std::vector<double> leaf_area(l.scene->num_patches(), 0);
    for (uint32_t e = 0; e < mesh.size(); ++e) {
        const Element& el = mesh.element(e);
        if (el.leaf()) {
            leaf_area[el.patch] += el.area;
            continue;
        }
        double children = 0;
        for (uint32_t q = 0; q < 4; ++q) children += mesh.element(el.first_child + q).area;
        EXPECT_NEAR(children, el.area, 1e-9 * el.area) << "element " << e;
    }
    for (uint32_t p = 0; p < l.scene->num_patches(); ++p) {
        // The scene's area is its polygon's in 3D; the elements' that of its projection on
        // the patch's plane, which differ for a slightly warped input quad.
        EXPECT_NEAR(leaf_area[p], l.scene->area(p), 1e-4 * l.scene->area(p)) << "patch " << p;
    }
    // Points spread over every patch land in a non-empty leaf whose cell holds them.
    Pcg32 rng(7, 1);
    for (uint32_t p = 0; p < l.scene->num_patches(); ++p) {
        const Patch& patch = l.scene->patch(p);
        for (int k = 0; k < 200; ++k) {
            const Triangle& t = PickTriangle(*l.scene, patch, rng.Uniform());
            const Vec3 x = UniformPointOnTriangle(t, rng.Uniform(), rng.Uniform());
            const ElementHit h = mesh.Locate(p, x);
            const Element& el = mesh.element(h.leaf);
            ASSERT_TRUE(el.leaf());
            ASSERT_FALSE(el.empty());
            ASSERT_EQ(el.patch, p);
            ASSERT_LT(h.quadrant, 4u);
            ASSERT_GT(el.quadrant_area[h.quadrant], 0);
        }
    }
}

// Every hit lands in exactly one leaf, and a split loses nothing: the walk is the same
// with or without elements, so the power the leaves of a patch received equals what the
// patch received in a plain continuous solve over the same paths.
TEST(Elements, NoHitLostOrScoredTwiceAcrossSplits) {
    Loaded l = LoadForTest("builtin:cornell");
    const uint64_t pass = 4 * kBlockPaths;
    Solver adaptive(*l.scene, *l.caster, ContinuousShooting(3),
                    MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true),
                    SplitAll(pass));
    PlayAdaptive(&adaptive, 3 * pass, pass);  // passes at 4 and 8 blocks, ends at 12
    ASSERT_EQ(adaptive.elements()->passes().size(), 3u);
    Solver plain(*l.scene, *l.caster, ContinuousShooting(3),
                 MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true));
    plain.RunBatch(pass);
    std::vector<RgbD> before(l.scene->num_patches());
    for (size_t i = 0; i < before.size(); ++i) before[i] = plain.accumulator().sum(i);
    plain.RunBatch(2 * pass);
    // The leaves were made at the second pass, from quadrants kept since the first: their
    // own sums hold the paths from the first pass on.
    const ElementMesh& mesh = *adaptive.elements();
    std::vector<RgbD> leaves(l.scene->num_patches());
    size_t checked = 0;
    for (uint32_t e = 0; e < mesh.size(); ++e) {
        const Element& el = mesh.element(e);
        if (!el.leaf() || el.empty()) continue;
        ASSERT_EQ(el.level, 2u);
        leaves[el.patch] += adaptive.accumulator().sum(ElementMesh::OwnSlot(e));
        ++checked;
    }
    ASSERT_GT(checked, 200u);
    for (uint32_t p = 0; p < l.scene->num_patches(); ++p) {
        for (int c = 0; c < 3; ++c) {
            const double expected =
                (plain.accumulator().sum(p)[c] - before[p][c]) * l.scene->area(p);
            // A patch's plain score is w (R / A) in float: equal to 1e-6.
            EXPECT_NEAR(leaves[p][c], expected, 1e-6 * std::abs(expected))
                << "patch " << p << " channel " << c;
        }
    }
}

// Furnace: B = 1 / (1 - R) = 2 at every point, so every element's average is 2.
TEST(Elements, LeavesAreUnbiasedInTheFurnaceAfterSplits) {
    Loaded l = LoadForTest("builtin:furnace");
    const uint64_t pass = 2 * kBlockPaths;
    AdaptiveOptions a = SplitAll(pass);
    a.min_edge = 1.0 / 8;  // three levels: 64 leaves a face, each with many hits
    Solver solver(*l.scene, *l.caster, ContinuousShooting(11),
                  MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true), a);
    PlayAdaptive(&solver, 64 * pass, pass);
    const ElementMesh& mesh = *solver.elements();
    const std::vector<PatchResult> r = mesh.Results(solver.accumulator());
    double max_z = 0, sum_z = 0;
    int n = 0;
    for (uint32_t e : mesh.Leaves()) {
        for (int c = 0; c < 3; ++c) {
            const double z = (r[e].radiosity[c] - 2.0) / std::sqrt(r[e].variance[c]);
            if (!std::isfinite(z)) {
                const Element& el = mesh.element(e);
                ADD_FAILURE() << "leaf " << e << " level " << el.level << " pass " << el.pass
                              << " area " << el.area << " B " << r[e].radiosity[c] << " var "
                              << r[e].variance[c];
                return;
            }
            max_z = std::max(max_z, std::abs(z));
            sum_z += z;
            ++n;
        }
    }
    EXPECT_EQ(mesh.num_leaves(), 6u * 64);
    EXPECT_LE(max_z, 4.5);
    // The leaves' mean z over n channels: sd about 1 / sqrt(n) for independent leaves
    // (the channels of one leaf are one sample), so 4.5 sqrt(3 / n) bounds it.
    EXPECT_LE(std::abs(sum_z / n), 4.5 * std::sqrt(3.0 / n));
}

// Point-to-polygon form factor from x (normal n) to a polygon, by Lambert's contour
// formula.
double PointToPolygon(const Vec3& x, const Vec3& n, const std::vector<Vec3>& poly) {
    double f = 0;
    for (size_t k = 0; k < poly.size(); ++k) {
        const Vec3 a = Normalize(poly[k] - x), b = Normalize(poly[(k + 1) % poly.size()] - x);
        const Vec3 c = Cross(a, b);
        const double len = Length(c);
        if (len <= 0) continue;
        f += std::acos(std::clamp(double(Dot(a, b)), -1.0, 1.0)) * Dot(n, c) / len;
    }
    return std::abs(f) / (2 * std::numbers::pi);
}

// An open scene with a known continuous answer: a square light facing down over a
// floor, nothing else, so b(x) = R E F(x -> light) exactly (the light does not reflect).
// Each leaf's mean is tested against the average of that over its polygon, with the
// criterion's own splits (which use the same samples as the means).
TEST(Elements, LeavesEstimateTheElementAverageOfTheContinuousSolution) {
    SceneBuilder b("floor under a light");
    const uint32_t floor = b.AddMaterial({"floor", Rgb(0.5f), Rgb(0.0f)}, "test");
    const uint32_t light = b.AddMaterial({"light", Rgb(0.0f), Rgb(1.0f)}, "test");
    const std::vector<Vec3> f{{0, 0, 0}, {0, 0, 1}, {1, 0, 1}, {1, 0, 0}};
    const std::vector<Vec3> lt{{0.4f, 0.3f, 0.4f}, {0.6f, 0.3f, 0.4f}, {0.6f, 0.3f, 0.6f},
                               {0.4f, 0.3f, 0.6f}};
    b.AddFace(f, floor, "floor");
    b.AddFace(lt, light, "light");
    Loaded l;
    l.scene = std::make_unique<Scene>(std::move(b).Build({}));
    l.caster = MakeEmbreeRayCaster(*l.scene);
    ASSERT_GT(l.scene->patch(0).normal.y, 0.99f);
    ASSERT_LT(l.scene->patch(1).normal.y, -0.99f);
    AdaptiveOptions a;
    a.enabled = true;
    a.first_pass_paths = 8 * kBlockPaths;
    a.min_edge = 1.0 / 16;
    Solver solver(*l.scene, *l.caster, ContinuousShooting(5),
                  MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true), a);
    PlayAdaptive(&solver, 256 * kBlockPaths, a.first_pass_paths);
    const ElementMesh& mesh = *solver.elements();
    const std::vector<PatchResult> r = mesh.Results(solver.accumulator());
    EXPECT_GT(mesh.num_leaves(), 16u) << "the light's falloff should have split the floor";
    double max_z = 0, sum_z = 0;
    int n = 0;
    for (uint32_t e : mesh.Leaves()) {
        if (mesh.element(e).patch != 0) continue;
        // The element's average of b by a 16 x 16 midpoint rule over its cell (every
        // floor element is a whole square cell).
        const std::vector<Vec3> poly = mesh.Polygon(e);
        ASSERT_EQ(poly.size(), 4u);
        double avg = 0;
        const Vec3 o = poly[0], du = poly[1] - poly[0], dv = poly[3] - poly[0];
        for (int i = 0; i < 16; ++i) {
            for (int j = 0; j < 16; ++j) {
                const Vec3 x = o + du * ((i + 0.5f) / 16) + dv * ((j + 0.5f) / 16);
                avg += 0.5 * PointToPolygon(x, Vec3(0, 1, 0), lt) / 256;
            }
        }
        const double z = (r[e].radiosity[0] - avg) / std::sqrt(r[e].variance[0]);
        max_z = std::max(max_z, std::abs(z));
        sum_z += z;
        ++n;
    }
    EXPECT_LE(max_z, 4.5);
    // A selection effect of the splits would show as a shift of the mean z: sd 1/sqrt(n).
    EXPECT_LE(std::abs(sum_z / n), 4.5 / std::sqrt(double(n)));
}

// The reported variance of a leaf after splits against the spread of independent runs
// on the same mesh (split_all makes the mesh independent of the samples).
TEST(Elements, ReportedVarianceMatchesTheSpreadAfterSplits) {
    Loaded l = LoadForTest("builtin:cornell");
    const uint64_t pass = 2 * kBlockPaths;
    const int runs = 24;
    std::vector<std::vector<PatchResult>> all;
    for (int s = 0; s < runs; ++s) {
        Solver solver(*l.scene, *l.caster, ContinuousShooting(100 + s),
                      MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true),
                      SplitAll(pass));
        PlayAdaptive(&solver, 12 * pass, pass);  // passes at 1, 2 and 4 times `pass`
        all.push_back(solver.elements()->Results(solver.accumulator()));
    }
    // Pooled over the leaves: mean reported variance over the runs' sample variance.
    Solver mesh_of(*l.scene, *l.caster, ContinuousShooting(100),
                   MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true),
                   SplitAll(pass));
    PlayAdaptive(&mesh_of, 12 * pass, pass);
    double reported = 0, observed = 0;
    for (uint32_t e : mesh_of.elements()->Leaves()) {
        if (!l.scene->emission(mesh_of.elements()->element(e).patch).IsZero()) continue;
        double mean = 0, var = 0, rep = 0;
        for (const auto& r : all) mean += r[e].radiosity[1] / runs;
        for (const auto& r : all) {
            var += (r[e].radiosity[1] - mean) * (r[e].radiosity[1] - mean) / (runs - 1);
            rep += r[e].variance[1] / runs;
        }
        reported += rep;
        observed += var;
    }
    // Over hundreds of leaves of 24 runs each the ratio's sd is a few per cent.
    EXPECT_NEAR(reported / observed, 1.0, 0.15);
}

// The same seed gives the same splits and the same sums on 1 and 2 threads and for any
// batch sizes, with the criterion deciding the splits.
TEST(Elements, SameSplitsAndSumsForAnyThreadsAndBatches) {
    Loaded l = LoadForTest("builtin:cornell");
    auto run = [&](int threads, uint64_t batch) {
        SceneAnalysis analysis(*l.scene, *l.caster);
        SolveOptions o = AdaptiveCornell(9, 150'000);
        o.walk.sampler = Sampler::kRqmc;
        o.batch_paths = batch;
        auto solve = std::make_unique<ProgressiveSolve>(*l.scene, *l.caster, analysis, o);
        tbb::task_arena arena(threads);
        arena.execute([&] { RunToEnd(solve.get()); });
        return solve;
    };
    auto a = run(1, 0), b = run(2, 7001);
    ASSERT_GT(a->elements()->num_leaves(), 100u);
    EXPECT_EQ(a->elements()->size(), b->elements()->size());
    EXPECT_TRUE(SameSums(a->solver().accumulator(), b->solver().accumulator()));
}

// The smooth picture is continuous across every shared edge of two leaves that are not
// discontinuous: at points along each leaf's edges, the leaf and its neighbour across the
// edge give the same value.
TEST(Elements, SmoothPictureHasNoCracks) {
    Loaded l = LoadForTest("builtin:cornell");
    SceneAnalysis analysis(*l.scene, *l.caster);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, AdaptiveCornell(4, 400'000));
    RunToEnd(&solve);
    const ElementMesh& mesh = *solve.elements();
    const std::vector<PatchResult> results = solve.ElementResults();
    const SmoothField field = mesh.Smooth(results);
    ASSERT_GT(mesh.num_leaves(), 100u);
    size_t compared = 0;
    for (uint32_t e : mesh.Leaves()) {
        const Element& el = mesh.element(e);
        if (el.discontinuous) continue;
        const double s = el.side();
        // Points at 1/8 .. 7/8 of the bottom and left edges, against the leaf below / to
        // the left (the top and right edges are another leaf's bottom and left).
        for (int k = 1; k < 8; ++k) {
            for (int side = 0; side < 2; ++side) {
                const double along = k / 8.0;
                if ((side == 0 && el.j0 == 0) || (side == 1 && el.i0 == 0)) continue;
                const uint32_t i = side == 0 ? uint32_t(el.i0 + along * s) : el.i0 - 1;
                const uint32_t j = side == 0 ? el.j0 - 1 : uint32_t(el.j0 + along * s);
                const ElementHit h = mesh.LocateLattice(el.patch, i, j);
                const Element& nb = mesh.element(h.leaf);
                // Across the patch's boundary (an empty cell's point goes to a sibling).
                if (nb.empty() || nb.discontinuous || i < nb.i0 || i >= nb.i0 + nb.side() ||
                    j < nb.j0 || j >= nb.j0 + nb.side()) {
                    continue;
                }
                // The point on the edge in each leaf's own coordinates.
                const double pi = side == 0 ? el.i0 + along * s : el.i0;
                const double pj = side == 0 ? el.j0 : el.j0 + along * s;
                const RgbD mine = mesh.EvaluateAt(field, e, (pi - el.i0) / s, (pj - el.j0) / s);
                const RgbD theirs = mesh.EvaluateAt(field, h.leaf, (pi - nb.i0) / nb.side(),
                                                    (pj - nb.j0) / nb.side());
                for (int c = 0; c < 3; ++c) {
                    ASSERT_NEAR(mine[c], theirs[c], 1e-9 * (std::abs(mine[c]) + 1e-12))
                        << "leaf " << e << " (" << el.i0 << "," << el.j0 << " s " << s
                        << " patch " << el.patch << ") and " << h.leaf << " (" << nb.i0
                        << "," << nb.j0 << " s " << nb.side() << ") at " << pi << "," << pj;
                    ASSERT_NEAR(mine[c], theirs[c], 1e-9 * (std::abs(mine[c]) + 1e-12))
                        << "leaf " << e << " and " << h.leaf << " edge " << side;
                }
                ++compared;
            }
        }
    }
    EXPECT_GT(compared, 500u);
}

// The area centroid of a convex polygon.
Vec3 Centroid(const std::vector<Vec3>& p) {
    Vec3 sum;
    double area = 0;
    for (size_t k = 1; k + 1 < p.size(); ++k) {
        const double a = Length(Cross(p[k] - p[0], p[k + 1] - p[0]));
        sum = sum + (p[0] + p[k] + p[k + 1]) * float(a / 3);
        area += a;
    }
    return sum * float(1 / area);
}

// The top cells of every patch at `edge`, as a solve's mesh starts, without the solve.
ElementMesh TopCells(const Loaded& l, double edge) {
    AdaptiveOptions a;
    a.enabled = true;
    a.initial_edge = edge;
    return ElementMesh(*l.scene, a);
}

// A result for every leaf of `mesh`, each `make(rng)` in leaf order (the other slots stay
// zero).
template <typename Make>
std::vector<PatchResult> LeafResults(const ElementMesh& mesh, uint64_t seed, Make make) {
    Pcg32 rng(seed, 1);
    std::vector<PatchResult> results(mesh.size());
    for (uint32_t e : mesh.Leaves()) results[e] = make(rng);
    return results;
}

// Leaves whose estimates are the element averages of a linear function f: the smooth
// picture should be f itself. The area-weighted means alone miss it along every patch's
// border, where a vertex sees only the leaves inside; the sweeps must bring the picture's
// RMS error, at the corners of the leaves' polygons (the patch's own points, clipped
// cells' included) and their centroids, and its largest error there, down at least
// 2-fold each (measured: 1.06% to 0.43%, 6.2% to 2.1%). Deterministic.
TEST(Elements, SmoothPictureOfALinearFunctionComesCloseToIt) {
    Loaded l = LoadForTest("builtin:cornell");
    // 0.55 m walls: every patch has clipped cells.
    const ElementMesh mesh = TopCells(l, 0.12);
    auto f = [](const Vec3& x) {
        return RgbD(1 + 0.8 * x.x + 0.5 * x.y + 0.3 * x.z, 2 - 0.4 * x.y,
                    1.5 + 0.6 * x.z);
    };
    std::vector<PatchResult> results(mesh.size());
    size_t clipped = 0;
    for (uint32_t e : mesh.Leaves()) {
        // The average of a linear f over the element is its value at the centroid.
        const std::vector<Vec3> polygon = mesh.Polygon(e);
        results[e].radiosity = f(Centroid(polygon));
        const Element& el = mesh.element(e);
        const Vec3 o = mesh.LatticePoint(el.patch, el.i0, el.j0);
        const double cell =
            Length(mesh.LatticePoint(el.patch, el.i0 + el.side(), el.j0) - o) *
            Length(mesh.LatticePoint(el.patch, el.i0, el.j0 + el.side()) - o);
        clipped += el.area < 0.999 * cell;
    }
    ASSERT_GT(clipped, 10u);
    auto errors = [&](int sweeps) {
        const SmoothField field = mesh.Smooth(results, sweeps);
        double sum2 = 0, worst = 0;
        size_t n = 0;
        for (uint32_t e : mesh.Leaves()) {
            std::vector<Vec3> points = mesh.Polygon(e);
            points.push_back(Centroid(points));
            for (const Vec3& x : points) {
                const RgbD shown = mesh.Evaluate(field, mesh.element(e).patch, x);
                const RgbD want = f(x);
                for (int ch = 0; ch < 3; ++ch) {
                    const double d = (shown[ch] - want[ch]) / want[ch];
                    sum2 += d * d;
                    worst = std::max(worst, std::abs(d));
                    ++n;
                }
            }
        }
        return std::pair{std::sqrt(sum2 / n), worst};
    };
    const auto [plain_rms, plain_worst] = errors(0);
    const auto [rms, worst] = errors(kSmoothSweeps);
    EXPECT_GT(plain_rms, 0.005);  // the flattening is there to remove
    EXPECT_LT(rms, plain_rms / 2) << plain_rms << " " << plain_worst << " " << worst;
    EXPECT_LT(worst, plain_worst / 2) << plain_worst << " " << rms;
}

// Where the leaves' own noise explains the mismatch, the sweeps leave the picture as the
// area-weighted means make it: a variance far above every squared residual scales the
// residuals to almost nothing.
TEST(Elements, SmoothPictureDoesNotFollowNoise) {
    Loaded l = LoadForTest("builtin:cornell");
    const ElementMesh mesh = TopCells(l, 0.1);
    std::vector<PatchResult> results = LeafResults(mesh, 7, [](Pcg32& rng) {
        PatchResult r;
        r.radiosity = RgbD(1 + 0.1 * rng.Uniform(), 1, 1);
        r.variance = RgbD(1e6, 1e6, 1e6);
        return r;
    });
    const SmoothField plain = mesh.Smooth(results, 0), swept = mesh.Smooth(results);
    for (uint32_t e : mesh.Leaves()) {
        for (uint32_t c = 0; c < 4; ++c) {
            ASSERT_NEAR(swept.corners[e][c][0], plain.corners[e][c][0], 1e-6);
        }
    }
    // With no variance the same residuals are followed.
    for (uint32_t e : mesh.Leaves()) results[e].variance = RgbD();
    const SmoothField followed = mesh.Smooth(results);
    double moved = 0;
    for (uint32_t e : mesh.Leaves()) {
        moved =
            std::max(moved, std::abs(followed.corners[e][0][0] - plain.corners[e][0][0]));
    }
    EXPECT_GT(moved, 0.01);
}

// Where the limits let the picture go. A vertex inside a patch stays within its leaves'
// estimates and one on the border goes past them by at most half the spread one ring
// further out, so with every estimate in [1, 2] no corner leaves [0.5, 2.5]. Noise with
// no variance is the hardest case: every residual is followed, and the leaves disagree.
TEST(Elements, SmoothPictureStaysWithinItsLimits) {
    Loaded l = LoadForTest("builtin:cornell");
    const ElementMesh mesh = TopCells(l, 0.05);
    const std::vector<PatchResult> results = LeafResults(mesh, 11, [](Pcg32& rng) {
        PatchResult r;
        const double b = 1 + (rng.Uniform() < 0.5 ? 0.0 : 1.0);
        r.radiosity = RgbD(b, 3 - b, 1.5);
        return r;
    });
    const SmoothField field = mesh.Smooth(results);
    double low = 1e300, high = -1e300;
    for (uint32_t e : mesh.Leaves()) {
        for (uint32_t c = 0; c < 4; ++c) {
            for (int ch = 0; ch < 3; ++ch) {
                low = std::min(low, field.corners[e][c][ch]);
                high = std::max(high, field.corners[e][c][ch]);
            }
        }
    }
    EXPECT_GE(low, 0.5);
    EXPECT_LE(high, 2.5);
    EXPECT_TRUE(low < 0.99 || high > 2.01) << "the border's reach was not used";
}

// The leaf mesh's PLY reads back: one face per leaf with the leaf's B, every vertex with
// the smooth value at its position, and shared vertices where the picture is continuous.
TEST(Elements, PlyRoundTrip) {
    Loaded l = LoadForTest("builtin:cornell");
    SceneAnalysis analysis(*l.scene, *l.caster);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, AdaptiveCornell(6, 200'000));
    RunToEnd(&solve);
    const ElementMesh& mesh = *solve.elements();
    const std::vector<PatchResult> results = solve.ElementResults();
    const PlyMesh ply = ReadPly(ElementPlyBytes(mesh, results, "test"));
    const std::vector<uint32_t> leaves = mesh.Leaves();
    ASSERT_EQ(ply.faces.size(), leaves.size());
    const SmoothField field = mesh.Smooth(results);
    size_t points = 0;
    for (size_t k = 0; k < leaves.size(); ++k) {
        const uint32_t e = leaves[k];
        for (int c = 0; c < 3; ++c) {
            EXPECT_EQ(ply.face_radiosity[k][c], float(results[e].radiosity[c]));
        }
        ASSERT_GE(ply.faces[k].size(), 3u);
        points += ply.faces[k].size();
        // At a vertex the picture is continuous (but at a discontinuous leaf's, which
        // keep their own value); the float position moves it by a rounding error.
        if (mesh.element(e).discontinuous) continue;
        for (uint32_t v : ply.faces[k]) {
            const RgbD at = mesh.Evaluate(field, mesh.element(e).patch, ply.positions[v]);
            for (int c = 0; c < 3; ++c) {
                EXPECT_NEAR(ply.vertex_radiosity[v][c], at[c], 2e-3 * (at[c] + 1e-3));
            }
        }
    }
    // Neighbouring leaves share their vertices: far fewer vertices than face corners.
    EXPECT_LT(ply.positions.size(), points / 2);
}

// The patch PLY carries B as floats too, per vertex and per face.
TEST(Output, PatchPlyRoundTrip) {
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SolveSpec spec;
    spec.paths = 20'000;
    auto solver = SolveForTest(l, spec);
    const std::vector<PatchResult> results = solver->Results();
    const PlyMesh ply = ReadPly(PlyBytes(*l.scene, results));
    ASSERT_EQ(ply.faces.size(), l.scene->num_patches());
    for (size_t i = 0; i < results.size(); ++i) {
        ASSERT_EQ(ply.faces[i].size(), l.scene->patch(i).vertex_count);
        for (int c = 0; c < 3; ++c) {
            EXPECT_EQ(ply.face_radiosity[i][c], float(results[i].radiosity[c]));
            EXPECT_EQ(ply.vertex_radiosity[ply.faces[i][0]][c], float(results[i].radiosity[c]));
        }
    }
    EXPECT_THROW(ReadPly("ply\nformat ascii 1.0\nend_header\n"), Error);
    EXPECT_THROW(ReadPly("ply\nformat binary_little_endian 1.0\nelement vertex 3\n"
                         "property float x\nend_header\n"),
                 Error);
}

// The Cornell box grouped: its floor is cut along the blocks' feet (scene_grouping.h),
// and an adaptive solve finds what the cut says. No ray reaches a footprint, so its
// leaves stay at B = 0 exactly, and every other piece of the floor is lit; the leaves
// beside a foot then need no splits down to the smallest size to show the jump.
TEST(Grouping, TheCornellBoxsFootprintsGetNoLight) {
    Loaded l;
    l.scene = std::make_unique<Scene>(
        GroupCoplanarPatches(MakeBuiltinScene("builtin:cornell", {})).scene);
    l.caster = MakeEmbreeRayCaster(*l.scene);
    const Scene& s = *l.scene;
    // The blocks' tops: the faces facing up above the floor.
    const uint32_t floor_material = s.patch(0).material;
    std::vector<uint32_t> tops;
    for (uint32_t p = 0; p < s.num_patches(); ++p) {
        if (s.patch(p).normal.y > 0.99f && s.patch(p).centroid.y > 0.01f) {
            tops.push_back(p);
        }
    }
    ASSERT_EQ(tops.size(), 2u);
    // Whether x, seen from above, lies inside patch p (convex, counter-clockwise).
    auto under = [&](uint32_t p, const Vec3& x) {
        const Patch& top = s.patch(p);
        for (uint32_t k = 0; k < top.vertex_count; ++k) {
            const Vec3& a = s.vertices()[top.first_vertex + k];
            const Vec3& b = s.vertices()[top.first_vertex + (k + 1) % top.vertex_count];
            if ((b.x - a.x) * (x.z - a.z) - (b.z - a.z) * (x.x - a.x) > 1e-6f)
                return false;
        }
        return true;
    };
    AdaptiveOptions a;
    a.enabled = true;
    a.first_pass_paths = 8 * kBlockPaths;
    Solver solver(s, *l.caster, ContinuousShooting(3),
                  MakeSurvivalPolicy(s, PolicySpec::Parse("reflectance"), true), a);
    PlayAdaptive(&solver, 64 * kBlockPaths, a.first_pass_paths);
    const ElementMesh& mesh = *solver.elements();
    const std::vector<PatchResult> r = mesh.Results(solver.accumulator());
    int footprint_leaves = 0, lit_pieces = 0;
    std::vector<double> floor_power(s.num_patches(), 0);
    for (uint32_t e : mesh.Leaves()) {
        const uint32_t p = mesh.element(e).patch;
        if (s.patch(p).material != floor_material || s.patch(p).normal.y < 0.99f ||
            s.patch(p).centroid.y > 1e-3f) {
            continue;
        }
        const bool covered =
            under(tops[0], s.patch(p).centroid) || under(tops[1], s.patch(p).centroid);
        if (covered) {
            ++footprint_leaves;
            EXPECT_EQ(r[e].radiosity.Sum(), 0.0) << "leaf " << e << " under a block";
        }
        floor_power[p] += r[e].radiosity.Sum() * mesh.element(e).area;
    }
    for (uint32_t p = 0; p < s.num_patches(); ++p) {
        if (s.patch(p).material != floor_material || s.patch(p).centroid.y > 1e-3f ||
            s.patch(p).normal.y < 0.99f) {
            continue;
        }
        if (under(tops[0], s.patch(p).centroid) || under(tops[1], s.patch(p).centroid)) {
            continue;
        }
        ++lit_pieces;
        EXPECT_GT(floor_power[p], 0) << "floor piece " << p;
    }
    EXPECT_GT(footprint_leaves, 0);
    EXPECT_GE(lit_pieces, 4);
}

// Over-tessellated input: a face pre-split into many coplanar triangles is grouped back
// into one patch.
TEST(Grouping, CoplanarTrianglesOfAFaceBecomeOnePatch) {
    SceneBuilder b("split floor");
    const uint32_t floor = b.AddMaterial({"floor", Rgb(0.5f), Rgb(0.0f)}, "test");
    const uint32_t light = b.AddMaterial({"light", Rgb(0.0f), Rgb(1.0f)}, "test");
    const int n = 10;
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
            const float x0 = float(i) / n, x1 = float(i + 1) / n;
            const float z0 = float(j) / n, z1 = float(j + 1) / n;
            b.AddFace(std::vector<Vec3>{{x0, 0, z0}, {x0, 0, z1}, {x1, 0, z1}}, floor, "t");
            b.AddFace(std::vector<Vec3>{{x0, 0, z0}, {x1, 0, z1}, {x1, 0, z0}}, floor, "t");
        }
    }
    b.AddFace(std::vector<Vec3>{{0.4f, 0.3f, 0.4f}, {0.6f, 0.3f, 0.4f}, {0.6f, 0.3f, 0.6f},
                                {0.4f, 0.3f, 0.6f}},
              light, "light");
    const Scene scene = std::move(b).Build({});
    ASSERT_EQ(scene.num_patches(), size_t(2 * n * n + 1));
    const Grouping g = GroupCoplanarPatches(scene);
    EXPECT_EQ(g.scene.num_patches(), 2u);
    EXPECT_EQ(g.merged_faces, size_t(2 * n * n - 1));
    EXPECT_NEAR(g.scene.area(0), 1.0, 1e-5);
    EXPECT_EQ(g.patch_group[2 * n * n], 1u);
}

}  // namespace
}  // namespace rad::testing
