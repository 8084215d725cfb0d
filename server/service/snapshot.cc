#include "service/snapshot.h"

#include <algorithm>
#include <iterator>

namespace rad::service {

const char* StateName(SolveState s) {
    switch (s) {
        case SolveState::kRunning:
            return "RUNNING";
        case SolveState::kPaused:
            return "PAUSED";
        case SolveState::kDone:
            return "DONE";
        case SolveState::kCancelled:
            return "CANCELLED";
        case SolveState::kFailed:
            return "FAILED";
    }
    return "?";
}

const ElementGeometry& MeshView::at(uint32_t id) const {
    // The last block whose first id is at or below `id`.
    auto it =
        std::upper_bound(blocks.begin(), blocks.end(), id,
                         [](uint32_t i, const std::shared_ptr<const ElementBlock>& b) {
                             return i < b->first;
                         });
    const ElementBlock& block = **std::prev(it);
    return block.elements[id - block.first];
}

SnapshotHub::SnapshotHub() : fan_out_([this] { FanOut(); }) {}

SnapshotHub::~SnapshotHub() { Close(); }

void SnapshotHub::Publish(std::shared_ptr<const Snapshot> snapshot) {
    {
        std::lock_guard lock(mu_);
        if (closed_) return;
        latest_ = snapshot;
        undelivered_ = std::move(snapshot);
    }
    changed_.notify_all();
}

std::shared_ptr<const Snapshot> SnapshotHub::Latest() const {
    std::lock_guard lock(mu_);
    return latest_;
}

std::shared_ptr<const Snapshot> SnapshotHub::Subscribe(
    std::shared_ptr<SnapshotListener> listener) {
    std::lock_guard lock(mu_);
    listeners_.push_back(std::move(listener));
    return latest_;
}

void SnapshotHub::Unsubscribe(const SnapshotListener* listener) {
    std::lock_guard lock(mu_);
    std::erase_if(listeners_, [&](const auto& l) { return l.get() == listener; });
}

void SnapshotHub::RequestPatches() {
    std::lock_guard lock(mu_);
    patches_requested_ = true;
}

bool SnapshotHub::TakePatchDemand() {
    std::lock_guard lock(mu_);
    bool wanted = patches_requested_;
    patches_requested_ = false;
    for (const auto& l : listeners_) wanted = wanted || l->WantsPatches();
    return wanted;
}

std::shared_ptr<const Snapshot> SnapshotHub::WaitForPatches() {
    std::unique_lock lock(mu_);
    auto ready = [&] {
        return latest_ && (latest_->results || IsFinal(latest_->state) || closed_);
    };
    if (!ready()) patches_requested_ = true;
    changed_.wait(lock, ready);
    return latest_;
}

void SnapshotHub::Close() {
    {
        std::lock_guard lock(mu_);
        if (closed_) return;
        closed_ = true;
    }
    changed_.notify_all();
    // Listeners never own the solve that owns this hub (watch streams drop their hold in
    // OnDone, on a gRPC thread), so Close never runs on the fan-out thread itself.
    if (fan_out_.joinable()) fan_out_.join();
}

void SnapshotHub::FanOut() {
    std::unique_lock lock(mu_);
    for (;;) {
        changed_.wait(lock, [&] { return undelivered_ || closed_; });
        if (!undelivered_) return;  // closed, nothing left to deliver
        std::shared_ptr<const Snapshot> snapshot = std::move(undelivered_);
        std::vector<std::shared_ptr<SnapshotListener>> listeners = listeners_;
        lock.unlock();
        for (const auto& l : listeners) l->OnSnapshot(snapshot);
        listeners.clear();
        lock.lock();
    }
}

}  // namespace rad::service
