// File: snapshot.h
// What a solve publishes after every batch, and how it reaches its watchers.
//
// A Snapshot is immutable once published and shared by pointer: every watcher of a solve
// sends from the same object, and a watcher that falls behind just holds on to an older
// one until it can take the newest. The SnapshotHub of a solve keeps the latest snapshot
// and hands new ones to its listeners from its own fan-out thread, so the solve's worker
// never waits for a watcher, and serialising messages never runs on the solve's threads.
//
// An adaptive solve's snapshots also hold its mesh (MeshView): the geometry of its
// elements, made once per refinement pass on the solve's worker and shared by every later
// snapshot, so that a stream sends each element once and serialises it from memory.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "engine/elements.h"
#include "engine/solve_options.h"
#include "engine/solver.h"
#include "engine/vec.h"

namespace rad::service {

enum class SolveState { kRunning, kPaused, kDone, kCancelled, kFailed };
inline bool IsFinal(SolveState s) {
    return s == SolveState::kDone || s == SolveState::kCancelled ||
           s == SolveState::kFailed;
}
const char* StateName(SolveState s);

enum class EventKind {
    kStarted,
    kPolicyChanged,
    kStoppingChanged,
    kPaused,
    kResumed,
    kFinished,
    kWarning,
    kWalkChanged,
    kPrediction
};

struct SolveEvent {
    uint32_t sequence = 0;  // 1, 2, ...
    EventKind kind = EventKind::kStarted;
    uint64_t batch_index = 0, paths = 0;
    uint32_t policy_epoch = 0;
    std::string description;
};

// When a solve stops by itself (the engine's rule).
using StoppingRule = rad::StoppingRule;
// Where the policy in force stands on the existence of its variance, and whether an
// earlier epoch's samples make the pooled variance untrustworthy (the engine's verdict).
using VarianceStatus = rad::VarianceVerdict;

// The closed-form prediction for one policy epoch (prediction.h).
struct PredictionReport {
    enum class State { kNotAsked, kPending, kReady, kUnavailable };
    State state = State::kNotAsked;
    uint32_t epoch = 0;
    std::string note;  // why unavailable, or caveats
    double rho = 0, rho_fourth = 0, ratio_ave = 0;
    double cost = 0;          // rays per path
    rad::RgbD area_variance;  // of one path, per channel, (W/m^2)^2
    double efficiency = 0;    // 1 / (mean area variance x cost)
    double seconds = 0;
};

// What a snapshot says besides the per-patch values: the solve core's progress, and what
// the service adds to it.
struct Progress {
    rad::SolveProgress solve;
    uint32_t threads = 0;    // the last batch ran on
    int64_t unix_nanos = 0;  // when the snapshot was taken
    PredictionReport prediction;
    double observed_area_variance = 0;  // with a prediction asked for
    double observed_cost = 0;
};

// One element as streams send it (pb::Element): what ElementMesh holds of it, and its
// polygon.
struct ElementGeometry {
    uint32_t parent = rad::Element::kNone;
    uint32_t patch = 0, level = 0;
    double area = 0;
    std::vector<rad::Vec3> polygon;  // ElementMesh::Polygon; empty for an empty element
};

// The elements made at one refinement pass (or the top cells, at the start).
struct ElementBlock {
    uint32_t first = 0;  // id of elements[0]
    std::vector<ElementGeometry> elements;
};

// An adaptive solve's mesh as it stood at one refinement pass; shared by the snapshots
// until the next pass.
struct MeshView {
    // Blocks of consecutive ids covering 0 .. size() - 1, in order; blocks are shared
    // with the views of earlier passes.
    std::vector<std::shared_ptr<const ElementBlock>> blocks;
    // A copy of the mesh at this pass, for exports (the solve's own keeps changing), and
    // the scene it refers to, kept alive with it.
    std::shared_ptr<const rad::Scene> scene;
    std::shared_ptr<const rad::ElementMesh> mesh;
    // Its non-empty leaves, in id order (ElementMesh::Leaves).
    std::vector<uint32_t> leaves;

    size_t size() const {
        return blocks.empty() ? 0 : blocks.back()->first + blocks.back()->elements.size();
    }
    // Element `id` (< size()).
    const ElementGeometry& at(uint32_t id) const;
};

struct Snapshot {
    uint64_t sequence = 0;  // 1, 2, ... per solve
    SolveState state = SolveState::kRunning;
    Progress progress;
    std::string stop_reason;
    std::shared_ptr<const std::vector<SolveEvent>> events;  // the whole history
    // B and its variance per patch; null when no one asked for them at this batch.
    std::shared_ptr<const std::vector<rad::PatchResult>> results;
    // Paths each patch's estimate is over; set with `results` (not for an adaptive
    // solve).
    std::shared_ptr<const std::vector<uint64_t>> paths;
    // Adaptive solves: the mesh at this snapshot (in every snapshot), and with `results`
    // B and its variance per element (ElementMesh::Results on mesh->mesh).
    std::shared_ptr<const MeshView> mesh;
    std::shared_ptr<const std::vector<rad::PatchResult>> element_results;
};

class SnapshotListener {
  public:
    virtual ~SnapshotListener() = default;
    // Whether snapshots should carry per-patch values while this listener is subscribed.
    virtual bool WantsPatches() const = 0;
    // Called from the hub's fan-out thread with each new latest snapshot (older ones the
    // thread had no time to deliver are skipped). Must not block.
    virtual void OnSnapshot(const std::shared_ptr<const Snapshot>& snapshot) = 0;
};

class SnapshotHub {
  public:
    SnapshotHub();
    ~SnapshotHub();  // closes the hub
    SnapshotHub(const SnapshotHub&) = delete;
    SnapshotHub& operator=(const SnapshotHub&) = delete;

    // Makes `snapshot` the latest and wakes the fan-out thread; never blocks on
    // listeners.
    void Publish(std::shared_ptr<const Snapshot> snapshot);
    std::shared_ptr<const Snapshot> Latest() const;

    // Adds a listener; returns the latest snapshot at that moment (the listener may get
    // it once more through OnSnapshot, so listeners drop sequences they have seen).
    std::shared_ptr<const Snapshot> Subscribe(std::shared_ptr<SnapshotListener> listener);
    // Removes a listener. A delivery already under way may still reach it once, so a
    // listener must stay safe to call after it unsubscribes (the hub holds a reference).
    void Unsubscribe(const SnapshotListener* listener);

    // Asks for per-patch values in the next snapshot (a late joiner, a result request).
    void RequestPatches();
    // For the solve's worker: whether the next snapshot should carry per-patch values.
    // Clears a request made with RequestPatches.
    bool TakePatchDemand();
    // Blocks until the latest snapshot carries per-patch values or is final; returns it.
    std::shared_ptr<const Snapshot> WaitForPatches();

    // Delivers what is pending and stops the fan-out thread. Publish after Close is
    // ignored.
    void Close();

  private:
    void FanOut();

    mutable std::mutex mu_;
    std::condition_variable changed_;
    std::shared_ptr<const Snapshot> latest_;
    std::shared_ptr<const Snapshot> undelivered_;
    std::vector<std::shared_ptr<SnapshotListener>> listeners_;
    bool patches_requested_ = false;
    bool closed_ = false;
    std::thread fan_out_;
};

}  // namespace rad::service
