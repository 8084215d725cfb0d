// File: tests/engine/checkpoint_test.cc
// Checkpoints (engine/checkpoint.h, engine/solve_checkpoint.h): a solve saved at a batch
// boundary and restored ends with the same results, bit for bit, as one that never
// stopped, for shooting (quasi-random paths) and gathering, across a scheduled policy
// change and a radiosity-driven pilot, inside an open block, on another thread count, and
// on adaptive elements (the mesh and its sums restored bit for bit, the element CSV and
// PLY bytes of a resumed solve those of an uninterrupted one); a truncated, corrupt or
// mismatched file is a clear error, never a crash.
#include "engine/checkpoint.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cstring>
#include <filesystem>
#include <sstream>

#include "engine/element_output.h"
#include "engine/error.h"
#include "engine/progressive_solve.h"
#include "engine/solve_checkpoint.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const std::string kBox = "builtin:box:w=1.0,h=0.8,d=1.3";

bool SameBits(const std::vector<PatchResult>& a, const std::vector<PatchResult>& b) {
    if (a.size() != b.size()) return false;
    return std::memcmp(a.data(), b.data(), a.size() * sizeof(PatchResult)) == 0;
}

SolveOptions Options(Estimator estimator, const std::string& policy, uint64_t paths) {
    SolveOptions o;
    o.walk.estimator = estimator;
    o.walk.seed = 11;
    o.policy = PolicySpec::Parse(policy);
    o.stopping.max_paths = paths;
    // Not a multiple of a block: boundaries fall inside blocks, which stay open.
    o.batch_paths = 1500;
    return o;
}

void RunBatches(ProgressiveSolve& solve, int threads, int batches = 1 << 30) {
    tbb::task_arena arena(threads);
    for (int k = 0; k < batches && solve.StopReason(0).empty(); ++k) {
        arena.execute([&] { solve.RunBatch(); });
    }
}

// The results of a solve run to its end without a stop.
std::vector<PatchResult> Uninterrupted(const Loaded& l, SceneAnalysis& analysis,
                                       const SolveOptions& o,
                                       const std::optional<SolveChange>& change) {
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    if (change) solve.ScheduleChange(*change);
    RunBatches(solve, 1);
    return solve.Results();
}

// Saves after `batches` batches on one thread, restores from the bytes and runs the rest
// on `threads` threads.
std::vector<PatchResult> Resumed(const Loaded& l, SceneAnalysis& analysis,
                                 const SolveOptions& o,
                                 const std::optional<SolveChange>& change, int batches,
                                 int threads) {
    std::string bytes;
    {
        ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
        if (change) solve.ScheduleChange(*change);
        RunBatches(solve, 1, batches);
        bytes = OfflineCheckpointBytes(FingerprintOf(*l.scene, o), solve, 1.5);
    }
    RestoredSolve r =
        RestoreOfflineCheckpoint(bytes, "test.ckpt", *l.scene, *l.caster, analysis, o);
    EXPECT_EQ(r.running_seconds, 1.5);
    RunBatches(*r.solve, threads);
    return r.solve->Results();
}

TEST(Checkpoint, ResumedShootingEndsWithTheSameBits) {
    Loaded l = LoadForTest("builtin:cornell", 0.25);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const SolveOptions o = Options(Estimator::kShooting, "reflectance", 30000);
    const auto want = Uninterrupted(l, analysis, o, {});
    for (int batches : {1, 4, 13}) {
        for (int threads : {1, 3}) {
            EXPECT_TRUE(SameBits(Resumed(l, analysis, o, {}, batches, threads), want))
                << batches << " batches, then " << threads << " threads";
        }
    }
}

TEST(Checkpoint, ResumedGatheringEndsWithTheSameBits) {
    Loaded l = LoadForTest("builtin:cornell", 0.25);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const SolveOptions o = Options(Estimator::kGathering, "constant:0.7", 30000);
    const auto want = Uninterrupted(l, analysis, o, {});
    SolveOptions other = o;
    other.walk.seed = 12;
    EXPECT_FALSE(SameBits(Uninterrupted(l, analysis, other, {}), want));
    for (int batches : {1, 7}) {
        EXPECT_TRUE(SameBits(Resumed(l, analysis, o, {}, batches, 2), want)) << batches;
    }
}

// A change scheduled for a later path count is saved with the solve and lands where it
// would have; one already applied is in the saved epoch.
TEST(Checkpoint, APolicyChangeMidRunLandsWhereItWouldHave) {
    Loaded l = LoadForTest("builtin:cornell", 0.25);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const SolveOptions o = Options(Estimator::kShooting, "reflectance", 30000);
    SolveChange change;
    change.policy = PolicySpec::Parse("constant:0.6");
    change.walk = WalkChange{};
    change.walk->estimator = Estimator::kGathering;
    change.walk->starts = Starts::kArea;
    change.at_paths = 12000;
    SolveOptions random = o;
    random.walk.sampler = Sampler::kRandom;  // quasi-random shooting cannot switch
    const auto want = Uninterrupted(l, analysis, random, change);
    for (int batches : {2, 11}) {  // before the change, and after it
        EXPECT_TRUE(SameBits(Resumed(l, analysis, random, change, batches, 2), want))
            << batches;
    }
    ProgressiveSolve after(*l.scene, *l.caster, analysis, random);
    after.ScheduleChange(change);
    RunBatches(after, 1, 11);
    const std::string bytes =
        OfflineCheckpointBytes(FingerprintOf(*l.scene, random), after, 0);
    RestoredSolve r = RestoreOfflineCheckpoint(bytes, "test.ckpt", *l.scene, *l.caster,
                                               analysis, random);
    EXPECT_EQ(r.solve->Progress(0).policy_epoch, 1u);
    EXPECT_EQ(r.solve->Progress(0).walk.estimator, Estimator::kGathering);
}

// A radiosity-driven policy's pilot: saved inside it, the policy is evaluated at the
// pilot's end from the same estimate.
TEST(Checkpoint, ThePilotOfARadiosityDrivenPolicyResumes) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const SolveOptions o = Options(Estimator::kGathering, "radiosity-driven", 60000);
    const auto want = Uninterrupted(l, analysis, o, {});
    for (int batches : {2, 20}) {  // in the pilot (6000 paths), and after it
        EXPECT_TRUE(SameBits(Resumed(l, analysis, o, {}, batches, 2), want)) << batches;
    }
}

TEST(Checkpoint, TheServiceStateRoundTrips) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const SolveOptions o = Options(Estimator::kShooting, "constant:0.8", 20000);
    const auto want = Uninterrupted(l, analysis, o, {});
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    RunBatches(solve, 1, 3);
    const std::string bytes = SolveStateBytes(solve);
    auto restored = RestoreSolveState(bytes, "s", *l.scene, *l.caster, analysis, o);
    EXPECT_EQ(restored->paths_done(), solve.paths_done());
    EXPECT_EQ(restored->Progress(0).batch_index, solve.Progress(0).batch_index);
    RunBatches(*restored, 2);
    EXPECT_TRUE(SameBits(restored->Results(), want));
    // A state is not an offline checkpoint, nor the reverse.
    try {
        RestoreOfflineCheckpoint(bytes, "s.ckpt", *l.scene, *l.caster, analysis, o);
        ADD_FAILURE() << "a solve state was read as an offline checkpoint";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find("of another kind"), std::string::npos)
            << e.what();
    }
}

std::string ErrorOf(const std::function<void()>& fn) {
    try {
        fn();
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
        return e.what();
    }
    return "";
}

struct Saved {
    Loaded l;
    std::unique_ptr<SceneAnalysis> analysis;
    SolveOptions options;
    std::string bytes;
};

Saved SaveOne() {
    Saved s;
    s.l = LoadForTest(kBox);
    s.analysis = std::make_unique<SceneAnalysis>(*s.l.scene, *s.l.caster);
    s.options = Options(Estimator::kShooting, "reflectance", 20000);
    ProgressiveSolve solve(*s.l.scene, *s.l.caster, *s.analysis, s.options);
    RunBatches(solve, 1, 2);
    s.bytes = OfflineCheckpointBytes(FingerprintOf(*s.l.scene, s.options), solve, 0);
    return s;
}

TEST(Checkpoint, ATruncatedFileIsAClearError) {
    Saved s = SaveOne();
    for (size_t n : {size_t(0), size_t(5), size_t(20), size_t(31), s.bytes.size() / 2,
                     s.bytes.size() - 1}) {
        const std::string message = ErrorOf([&] {
            RestoreOfflineCheckpoint(s.bytes.substr(0, n), "x.ckpt", *s.l.scene,
                                     *s.l.caster, *s.analysis, s.options);
        });
        EXPECT_NE(message.find("checkpoint x.ckpt is "), std::string::npos) << n;
        if (n >= 32) {
            EXPECT_NE(message.find("truncated: its header promises"), std::string::npos)
                << message;
        }
    }
}

TEST(Checkpoint, ACorruptFileIsAClearError) {
    Saved s = SaveOne();
    for (size_t at : {size_t(40), s.bytes.size() / 3, s.bytes.size() - 3}) {
        std::string bad = s.bytes;
        bad[at] ^= 0x10;
        EXPECT_NE(ErrorOf([&] {
                      RestoreOfflineCheckpoint(bad, "x.ckpt", *s.l.scene, *s.l.caster,
                                               *s.analysis, s.options);
                  }).find("do not match their checksum"),
                  std::string::npos)
            << at;
    }
    EXPECT_NE(ErrorOf([&] {
                  RestoreOfflineCheckpoint("hello world, not a checkpoint at all",
                                           "x.ckpt", *s.l.scene, *s.l.caster, *s.analysis,
                                           s.options);
              }).find("not a radiosity checkpoint"),
              std::string::npos);
}

// Damage that the checksum cannot see (a payload sealed again after it was changed): a
// clear error or a state that loads, never a crash or a huge allocation.
TEST(Checkpoint, ADamagedPayloadNeverCrashes) {
    Saved s = SaveOne();
    const std::string_view payload =
        OpenCheckpoint(s.bytes, CheckpointKind::kOfflineSolve, "x");
    int errors = 0, loaded = 0;
    for (size_t at = 0; at < payload.size(); at += 1 + at / 64) {
        for (uint8_t flip : {uint8_t(0x01), uint8_t(0x80), uint8_t(0xff)}) {
            std::string p(payload);
            p[at] ^= char(flip);
            const std::string sealed = SealCheckpoint(CheckpointKind::kOfflineSolve, p);
            try {
                RestoreOfflineCheckpoint(sealed, "x.ckpt", *s.l.scene, *s.l.caster,
                                         *s.analysis, s.options);
                ++loaded;
            } catch (const Error& e) {
                ++errors;
                EXPECT_FALSE(std::string(e.what()).empty());
            }
        }
    }
    EXPECT_GT(errors, 0);
    EXPECT_GT(loaded, 0);  // a changed sum is still a state
}

TEST(Checkpoint, OtherOptionsAreRefusedByName) {
    Saved s = SaveOne();
    SolveOptions other = s.options;
    other.walk.seed = 12;
    other.stopping.max_paths = 30000;
    const std::string message = ErrorOf([&] {
        RestoreOfflineCheckpoint(s.bytes, "x.ckpt", *s.l.scene, *s.l.caster, *s.analysis,
                                 other);
    });
    EXPECT_NE(message.find("checkpoint x.ckpt was written for another solve (seed is 11 "
                           "there, 12 here; path budget is 20000 there, 30000 here)"),
              std::string::npos)
        << message;
    // A time budget or a target error may change: they only decide when it stops.
    SolveOptions later = s.options;
    later.stopping.max_seconds = 3;
    later.stopping.target_relative_error = 0.01;
    later.threads = 1;
    EXPECT_NO_THROW(RestoreOfflineCheckpoint(s.bytes, "x.ckpt", *s.l.scene, *s.l.caster,
                                             *s.analysis, later));
    // Another scene.
    Loaded cornell = LoadForTest("builtin:cornell", 0.25);
    SceneAnalysis analysis(*cornell.scene, *cornell.caster);
    EXPECT_NE(ErrorOf([&] {
                  RestoreOfflineCheckpoint(s.bytes, "x.ckpt", *cornell.scene,
                                           *cornell.caster, analysis, s.options);
              }).find("scene is "),
              std::string::npos);
}

// A file of format version 1 (before adaptive elements) holds what version 2 holds for
// any other solve, and is read; a version this build does not know is refused by number.
TEST(Checkpoint, VersionOneFilesAreReadAndUnknownVersionsRefused) {
    Saved s = SaveOne();
    auto with_version = [&](uint32_t v) {
        std::string b = s.bytes;
        // After the magic; the checksum is the payload's alone.
        std::memcpy(b.data() + 8, &v, sizeof v);
        return b;
    };
    EXPECT_NO_THROW(RestoreOfflineCheckpoint(with_version(1), "x.ckpt", *s.l.scene,
                                             *s.l.caster, *s.analysis, s.options));
    for (uint32_t v : {0u, 3u}) {
        EXPECT_NE(ErrorOf([&] {
                      RestoreOfflineCheckpoint(with_version(v), "x.ckpt", *s.l.scene,
                                               *s.l.caster, *s.analysis, s.options);
                  })
                      .find("checkpoint x.ckpt is of format version " +
                            std::to_string(v) + "; this build reads versions 1 to 2"),
                  std::string::npos)
            << v;
    }
}

// Adaptive elements: shooting with continuous transitions, passes at 2, 4, 8, ... blocks
// so that a short solve refines several times, and boundaries inside blocks.
SolveOptions Adaptive(uint64_t paths,
                      AdaptiveOptions::Gain gain = AdaptiveOptions::Gain::kFlat) {
    SolveOptions o = Options(Estimator::kShooting, "reflectance", paths);
    o.walk.transition = Transition::kContinuous;
    o.adaptive.enabled = true;
    o.adaptive.first_pass_paths = 2 * kBlockPaths;
    o.adaptive.max_elements = 300;
    // Large enough that leaves reach it and some are marked discontinuous.
    o.adaptive.min_edge = 0.1;
    o.adaptive.gain = gain;
    return o;
}

bool SameBits(const void* a, const void* b, size_t n) {
    return std::memcmp(a, b, n) == 0;
}

// Every field of every element, the areas bit for bit.
void ExpectSameMesh(const ElementMesh& a, const ElementMesh& b) {
    ASSERT_EQ(a.size(), b.size());
    EXPECT_EQ(a.num_leaves(), b.num_leaves());
    EXPECT_EQ(a.passes(), b.passes());
    for (uint32_t e = 0; e < a.size(); ++e) {
        const Element &x = a.element(e), &y = b.element(e);
        EXPECT_TRUE(x.patch == y.patch && x.parent == y.parent &&
                    x.first_child == y.first_child && x.level == y.level &&
                    x.i0 == y.i0 && x.j0 == y.j0 && x.pass == y.pass &&
                    x.discontinuous == y.discontinuous &&
                    SameBits(&x.area, &y.area, sizeof x.area) &&
                    SameBits(x.quadrant_area.data(), y.quadrant_area.data(),
                             sizeof x.quadrant_area))
            << "element " << e;
    }
}

// Every estimate the solve reads (an element's own since its parent was made, and its
// quadrants' since it was made), bit for bit.
void ExpectSameEstimates(const ElementMesh& mesh, const Accumulator& a,
                         const Accumulator& b) {
    for (uint32_t e = 0; e < mesh.size(); ++e) {
        std::vector<PatchEstimate> x{mesh.Estimate(a, e)}, y{mesh.Estimate(b, e)};
        for (uint32_t q = 0; q < 4; ++q) {
            x.push_back(mesh.QuadrantEstimate(a, e, q));
            y.push_back(mesh.QuadrantEstimate(b, e, q));
        }
        EXPECT_TRUE(SameBits(x.data(), y.data(), x.size() * sizeof(PatchEstimate)))
            << "element " << e;
    }
}

struct ElementFiles {
    std::string csv, ply;
};

ElementFiles FilesOf(const ProgressiveSolve& solve) {
    const std::vector<PatchResult> results = solve.ElementResults();
    std::ostringstream csv;
    WriteElementCsv(csv, *solve.elements(), results);
    return {csv.str(), ElementPlyBytes(*solve.elements(), results)};
}

TEST(Checkpoint, AnAdaptiveSolveRoundTripsBitForBit) {
    Loaded l = LoadForTest("builtin:cornell");
    SceneAnalysis analysis(*l.scene, *l.caster);
    const SolveOptions o = Adaptive(60000);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    RunBatches(solve, 1, 21);  // 31,500 paths: four passes, and a block open
    const ElementMesh& mesh = *solve.elements();
    ASSERT_EQ(mesh.passes().size(), 5u);
    ASSERT_GT(mesh.size(), ElementMesh(*l.scene, o.adaptive).size()) << "nothing split";
    ASSERT_TRUE(solve.solver().accumulator().has_open_block());
    size_t discontinuous = 0;
    for (uint32_t e = 0; e < mesh.size(); ++e) discontinuous += mesh.element(e).discontinuous;
    ASSERT_GT(discontinuous, 0u) << "no element to check the flag on";
    const std::string bytes =
        OfflineCheckpointBytes(FingerprintOf(*l.scene, o), solve, 2);
    RestoredSolve r =
        RestoreOfflineCheckpoint(bytes, "a.ckpt", *l.scene, *l.caster, analysis, o);
    const ElementMesh& back = *r.solve->elements();
    ExpectSameMesh(mesh, back);
    const Accumulator &was = solve.solver().accumulator(),
                      &is = r.solve->solver().accumulator();
    EXPECT_TRUE(SameSums(was, is));
    ExpectSameEstimates(mesh, was, is);
    EXPECT_TRUE(SameBits(r.solve->ElementResults(), solve.ElementResults()));
    EXPECT_EQ(r.solve->Progress(0).refinement_passes, 4u);
    EXPECT_EQ(r.solve->NextBatchPaths(), solve.NextBatchPaths());
    // Saved again, the solver's state is the same bytes (the mesh, its marks and the
    // accumulator's every sum, the open block's and the randomizations' included).
    CheckpointWriter a, b;
    solve.solver().Save(a);
    r.solve->solver().Save(b);
    EXPECT_TRUE(a.bytes() == b.bytes());
}

// Stopped after K batches (before the first pass, between passes, inside a block),
// restored from the file (or from the service's state) and run on to the budget on 1 or 3
// threads: the element CSV and PLY are the uninterrupted solve's, byte for byte.
TEST(Checkpoint, AResumedAdaptiveSolveWritesTheSameCsvAndPly) {
    Loaded l = LoadForTest("builtin:cornell");
    SceneAnalysis analysis(*l.scene, *l.caster);
    for (auto gain : {AdaptiveOptions::Gain::kFlat, AdaptiveOptions::Gain::kSmooth}) {
        const SolveOptions o = Adaptive(60000, gain);
        ProgressiveSolve whole(*l.scene, *l.caster, analysis, o);
        RunBatches(whole, 1);
        ASSERT_EQ(whole.paths_done(), 60000u);
        const ElementFiles want = FilesOf(whole);
        const Fingerprint fingerprint = FingerprintOf(*l.scene, o);
        for (int batches : {1, 3, 22}) {
            for (int threads : {1, 3}) {
                std::string bytes;
                {
                    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
                    RunBatches(solve, 1, batches);
                    bytes = OfflineCheckpointBytes(fingerprint, solve, 0);
                }
                RestoredSolve r = RestoreOfflineCheckpoint(
                    bytes, "a.ckpt", fingerprint, *l.scene, *l.caster, analysis, o);
                RunBatches(*r.solve, threads);
                const ElementFiles got = FilesOf(*r.solve);
                EXPECT_TRUE(got.csv == want.csv && got.ply == want.ply)
                    << batches << " batches, then " << threads << " threads";
                ExpectSameMesh(*whole.elements(), *r.solve->elements());
            }
        }
        // The service's state (no fingerprint) restores the mesh the same way.
        ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
        RunBatches(solve, 1, 9);
        auto restored = RestoreSolveState(SolveStateBytes(solve), "s", *l.scene,
                                          *l.caster, analysis, o);
        RunBatches(*restored, 2);
        const ElementFiles got = FilesOf(*restored);
        EXPECT_TRUE(got.csv == want.csv && got.ply == want.ply);
    }
}

struct SavedAdaptive {
    Loaded l;
    std::unique_ptr<SceneAnalysis> analysis;
    SolveOptions options;
    std::string bytes;
    std::string mesh;  // the mesh's part of the payload (ElementMesh::Save)
    size_t tops = 0;
};

SavedAdaptive SaveAdaptive() {
    SavedAdaptive s;
    s.l = LoadForTest("builtin:cornell");
    s.analysis = std::make_unique<SceneAnalysis>(*s.l.scene, *s.l.caster);
    s.options = Adaptive(60000);
    ProgressiveSolve solve(*s.l.scene, *s.l.caster, *s.analysis, s.options);
    RunBatches(solve, 1, 21);
    s.bytes = OfflineCheckpointBytes(FingerprintOf(*s.l.scene, s.options), solve, 0);
    CheckpointWriter mesh;
    solve.elements()->Save(mesh);
    s.mesh = mesh.bytes();
    s.tops = ElementMesh(*s.l.scene, s.options.adaptive).size();
    return s;
}

std::string RestoreError(const SavedAdaptive& s, const std::string& bytes) {
    return ErrorOf([&] {
        RestoreOfflineCheckpoint(bytes, "a.ckpt", *s.l.scene, *s.l.caster, *s.analysis,
                                 s.options);
    });
}

TEST(Checkpoint, ATruncatedOrCorruptAdaptiveCheckpointIsAClearError) {
    SavedAdaptive s = SaveAdaptive();
    const size_t header =
        s.bytes.size() -
        OpenCheckpoint(s.bytes, CheckpointKind::kOfflineSolve, "x").size();
    const size_t mesh_at = s.bytes.find(s.mesh);
    ASSERT_NE(mesh_at, std::string::npos);
    for (size_t n :
         {size_t(20), mesh_at + 10, mesh_at + s.mesh.size() / 2, s.bytes.size() - 1}) {
        EXPECT_NE(
            RestoreError(s, s.bytes.substr(0, n)).find("checkpoint a.ckpt is truncated"),
            std::string::npos)
            << n;
    }
    for (size_t at : {mesh_at + 3, mesh_at + s.mesh.size() / 2, s.bytes.size() - 5}) {
        std::string bad = s.bytes;
        bad[at] ^= 0x04;
        EXPECT_NE(
            RestoreError(s, bad).find("checkpoint a.ckpt is corrupt: its contents do "
                                      "not match their checksum"),
            std::string::npos)
            << at;
    }
    // Damage the checksum cannot see (sealed again after the change), in the mesh: a
    // clear error naming what does not fit.
    auto resealed = [&](size_t at, uint32_t value) {
        std::string p(OpenCheckpoint(s.bytes, CheckpointKind::kOfflineSolve, "x"));
        std::memcpy(p.data() + (at - header), &value, sizeof value);
        return SealCheckpoint(CheckpointKind::kOfflineSolve, p);
    };
    auto field = [&](size_t element, int k) {
        return mesh_at + 8 + element * 25 + 4 * k;
    };
    const size_t child = s.tops + 1;                             // of the first split
    EXPECT_NE(RestoreError(s, resealed(field(child, 3), 12345))  // its i0
                  .find("checkpoint a.ckpt is corrupt: adaptive element " +
                        std::to_string(child) + " is not what its parent's split makes"),
              std::string::npos);
    EXPECT_NE(
        RestoreError(s, resealed(field(s.tops, 1), uint32_t(s.tops + 2)))  // its parent
            .find("adaptive element " + std::to_string(s.tops) +
                  " comes before its parent"),
        std::string::npos);
    EXPECT_NE(RestoreError(s, resealed(field(2, 3), 7))
                  .find("adaptive element 2 is not a "
                        "top cell here"),
              std::string::npos);
    EXPECT_NE(RestoreError(s, resealed(mesh_at, 7))
                  .find("it lists 7 adaptive elements, where the scene has " +
                        std::to_string(s.tops) + " top cells"),
              std::string::npos);
}

// Every byte of the mesh's part, and of the options before it and the pass after the
// solve's state, changed and sealed again: a clear error or a state that loads, never a
// crash (the sanitizer builds run this) or a huge allocation.
TEST(Checkpoint, ADamagedAdaptivePayloadNeverCrashes) {
    SavedAdaptive s = SaveAdaptive();
    const std::string_view payload =
        OpenCheckpoint(s.bytes, CheckpointKind::kOfflineSolve, "x");
    const size_t mesh_at = payload.find(s.mesh);
    ASSERT_NE(mesh_at, std::string::npos);
    std::vector<size_t> places;
    const size_t options_bytes = 8 + 8 + 8 + 8 + 8 + 1 + 8 + 1;
    for (size_t at = mesh_at - options_bytes; at < mesh_at + s.mesh.size();
         at += 1 + (at - mesh_at + options_bytes) / 32) {
        places.push_back(at);
    }
    for (size_t at = payload.size() - 8; at < payload.size(); ++at) places.push_back(at);
    int errors = 0, loaded = 0;
    for (size_t at : places) {
        for (uint8_t flip : {uint8_t(0x01), uint8_t(0x80), uint8_t(0xff)}) {
            std::string p(payload);
            p[at] ^= char(flip);
            try {
                RestoreOfflineCheckpoint(SealCheckpoint(CheckpointKind::kOfflineSolve, p),
                                         "a.ckpt", *s.l.scene, *s.l.caster, *s.analysis,
                                         s.options);
                ++loaded;
            } catch (const Error& e) {
                ++errors;
                EXPECT_NE(std::string(e.what()).find("a.ckpt"), std::string::npos)
                    << e.what();
            }
        }
    }
    EXPECT_GT(errors, 0);
    EXPECT_GT(loaded, 0);  // a discontinuous flag or a pass's path count is still a state
}

// What decides an adaptive solve's splits is in its fingerprint; a resume with other
// element options (or another target error, which ends the refinement) is refused by
// name.
TEST(Checkpoint, OtherAdaptiveOptionsAreRefusedByName) {
    SavedAdaptive s = SaveAdaptive();
    SolveOptions other = s.options;
    other.adaptive.max_elements = 500;
    other.stopping.target_relative_error = 0.05;
    const std::string message = ErrorOf([&] {
        RestoreOfflineCheckpoint(s.bytes, "a.ckpt", *s.l.scene, *s.l.caster, *s.analysis,
                                 other);
    });
    EXPECT_NE(
        message.find("element budget is 300 there, 500 here; element target error is "
                     "0 there, 0.050000000000000003 here"),
        std::string::npos)
        << message;
    SolveOptions uniform = s.options;
    uniform.adaptive = AdaptiveOptions{};
    EXPECT_NE(ErrorOf([&] {
                  RestoreOfflineCheckpoint(s.bytes, "a.ckpt", *s.l.scene, *s.l.caster,
                                           *s.analysis, uniform);
              }).find("adaptive elements is on there, off here"),
              std::string::npos);
}

// Sealing in place (the writer's own memory, header room first) gives the bytes sealing
// a copy does.
TEST(Checkpoint, SealingInPlaceIsSealingACopy) {
    Saved s = SaveOne();
    const std::string_view payload =
        OpenCheckpoint(s.bytes, CheckpointKind::kOfflineSolve, "x");
    CheckpointWriter w = CheckpointWriter::ForSealing(std::string(5000, 'y'));
    w.Str(payload.substr(8));  // any payload
    const std::string copy(w.bytes().substr(w.bytes().size() - (payload.size() - 8 + 8)));
    EXPECT_EQ(SealInPlace(CheckpointKind::kSolveState, std::move(w)),
              SealCheckpoint(CheckpointKind::kSolveState, copy));
}

TEST(Checkpoint, FilesAreWrittenAtomically) {
    const std::string dir =
        (std::filesystem::temp_directory_path() / "rad_checkpoint_test").string();
    std::filesystem::create_directories(dir);
    const std::string path = dir + "/a.ckpt";
    WriteFileAtomically(path, "first");
    WriteFileAtomically(path, "second");
    EXPECT_EQ(ReadWholeFile(path), "second");
    size_t files = 0;
    for (const auto& entry : std::filesystem::directory_iterator(dir)) {
        (void)entry;
        ++files;  // no temporary file left beside it
    }
    EXPECT_EQ(files, 1u);
    try {
        ReadWholeFile(dir + "/missing.ckpt");
        ADD_FAILURE();
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    }
    std::filesystem::remove_all(dir);
}

// The writer the CLI and the service use: the newest bytes win, Flush waits for the
// disk and reports a failed write, Remove leaves nothing behind.
TEST(Checkpoint, TheBackgroundWriterKeepsTheNewest) {
    const std::string dir =
        (std::filesystem::temp_directory_path() / "rad_checkpoint_writer_test").string();
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    {
        AsyncFileWriter writer;
        for (int k = 0; k < 50; ++k) writer.Submit(dir + "/a", std::to_string(k));
        writer.Submit(dir + "/b", "b");
        writer.Flush();
        EXPECT_EQ(ReadWholeFile(dir + "/a"), "49");
        EXPECT_EQ(ReadWholeFile(dir + "/b"), "b");
        writer.Submit(dir + "/b", "again");
        writer.Remove(dir + "/b");
        writer.Flush();
        EXPECT_FALSE(std::filesystem::exists(dir + "/b"));
        writer.Submit(dir + "/no/such/dir/c", "c");
        try {
            writer.Flush();
            ADD_FAILURE() << "a write into a missing directory was not reported";
        } catch (const Error& e) {
            EXPECT_EQ(e.code(), ErrorCode::kInternal);
            EXPECT_NE(std::string(e.what()).find("no/such/dir/c"), std::string::npos);
        }
        writer.Submit(dir + "/d", "d");  // the error was reported once
        EXPECT_EQ(writer.TakeSpare().capacity(), std::string().capacity());  // none kept
    }
    EXPECT_EQ(ReadWholeFile(dir + "/d"), "d");  // written before the writer went
    // Kept for the next checkpoint: the latest bytes' memory, emptied, once.
    AsyncFileWriter keeping(/*keep_spare=*/true);
    const std::string big(100000, 'x');
    keeping.Submit(dir + "/e", big);
    keeping.Flush();
    const std::string spare = keeping.TakeSpare();
    EXPECT_TRUE(spare.empty());
    EXPECT_GE(spare.capacity(), big.size());
    EXPECT_LT(keeping.TakeSpare().capacity(), big.size());
    std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rad::testing
