// File: service_context.h
// What the streaming reactors need from the service that creates them: the server's
// limits, its scene store, the job runner that heavy work goes to, and whether it is
// still serving. The service hands each reactor this rather than itself, so that the
// reactors do not depend on the service class and the two do not include each other.
#pragma once

#include <atomic>

#include "engine/error.h"
#include "service/jobs.h"
#include "service/limits.h"
#include "service/scene_store.h"

namespace rad::service {

class ServiceContext {
  public:
    // Holds references: the service owns all four and outlives every call it serves.
    ServiceContext(const Limits& limits, SceneStore& scenes, JobRunner& jobs,
                   const std::atomic<bool>& shutting_down)
        : limits_(limits), scenes_(scenes), jobs_(jobs), shutting_down_(shutting_down) {}

    const Limits& limits() const { return limits_; }
    SceneStore& scenes() const { return scenes_; }
    JobRunner& jobs() const { return jobs_; }
    // Throws rad::Error(kCancelled) once the server has begun to shut down, so that no
    // new work starts.
    void CheckServing() const {
        if (shutting_down_) {
            throw rad::Error(ErrorCode::kCancelled, "the server is shutting down");
        }
    }

  private:
    const Limits& limits_;
    SceneStore& scenes_;
    JobRunner& jobs_;
    const std::atomic<bool>& shutting_down_;
};

}  // namespace rad::service
