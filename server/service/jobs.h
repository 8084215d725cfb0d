// File: jobs.h
// Background threads for the work an RPC starts but a gRPC thread must not do: building a
// scene (seconds for a large one), preparing a solve, rendering an export. Each job gets
// a thread of its own, so a slow job never holds up another; Join waits for all of them.
#pragma once

#include <condition_variable>
#include <functional>
#include <list>
#include <mutex>
#include <thread>

namespace rad::service {

class JobRunner {
  public:
    JobRunner() = default;
    ~JobRunner() { Join(); }
    JobRunner(const JobRunner&) = delete;
    JobRunner& operator=(const JobRunner&) = delete;

    // Runs `job` on a new thread. The job must catch its own exceptions.
    void Run(std::function<void()> job);
    // Waits for every job started so far.
    void Join();

  private:
    struct Job {
        std::thread thread;
        bool done = false;
    };
    void ReapLocked();  // joins finished jobs' threads

    std::mutex mu_;
    std::condition_variable job_done_;
    std::list<Job> jobs_;
};

}  // namespace rad::service
