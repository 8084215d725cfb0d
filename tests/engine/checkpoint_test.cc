// File: tests/engine/checkpoint_test.cc
// Checkpoints (engine/checkpoint.h, engine/solve_checkpoint.h): a solve saved at a batch
// boundary and restored ends with the same results, bit for bit, as one that never
// stopped, for shooting (quasi-random paths) and gathering, across a scheduled policy
// change and a radiosity-driven pilot, inside an open block, and on another thread
// count; a truncated, corrupt or mismatched file is a clear error, never a crash.
#include "engine/checkpoint.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cstring>
#include <filesystem>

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
        bytes = OfflineCheckpointBytes(*l.scene, o, solve, 1.5);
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
    const std::string bytes = OfflineCheckpointBytes(*l.scene, random, after, 0);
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
    s.bytes = OfflineCheckpointBytes(*s.l.scene, s.options, solve, 0);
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

TEST(Checkpoint, AdaptiveElementsAreRefused) {
    Loaded l = LoadForTest("builtin:cornell");
    SceneAnalysis analysis(*l.scene, *l.caster);
    SolveOptions o = Options(Estimator::kShooting, "reflectance", 20000);
    o.walk.transition = Transition::kContinuous;
    o.adaptive.enabled = true;
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    try {
        OfflineCheckpointBytes(*l.scene, o, solve, 0);
        ADD_FAILURE() << "an adaptive solve was checkpointed";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
        EXPECT_NE(std::string(e.what()).find("adaptive elements cannot be checkpointed"),
                  std::string::npos);
    }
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
    }
    EXPECT_EQ(ReadWholeFile(dir + "/d"), "d");  // written before the writer went
    std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace rad::testing
