#include "service/jobs.h"

namespace rad::service {

void JobRunner::Run(std::function<void()> job) {
    std::lock_guard lock(mu_);
    ReapLocked();
    Job& j = jobs_.emplace_back();
    // The list never moves its elements, so `j` stays valid until ReapLocked erases it,
    // which it does only after the thread has marked it done under the lock.
    j.thread = std::thread([this, &j, job = std::move(job)] {
        job();
        std::lock_guard done_lock(mu_);
        j.done = true;
        job_done_.notify_all();
    });
}

void JobRunner::ReapLocked() {
    for (auto it = jobs_.begin(); it != jobs_.end();) {
        if (it->done) {
            it->thread.join();  // it has released the lock and is exiting
            it = jobs_.erase(it);
        } else {
            ++it;
        }
    }
}

void JobRunner::Join() {
    std::unique_lock lock(mu_);
    for (;;) {
        ReapLocked();
        if (jobs_.empty()) return;
        job_done_.wait(lock);
    }
}

}  // namespace rad::service
