// RadiosityServiceImpl::SampleMetrics: what a metrics scrape reads of the service at that
// moment (metrics.h, ServiceSample). A unit of its own, as state_restore.cc is for
// UseStateDir, because it needs the service's class while the service includes the
// registry's header (metrics.h) to bump counters.
#include "service/metrics.h"
#include "service/radiosity_service.h"

namespace rad::service {

// It reads the service's state under its locks and nothing else, so that a scrape never
// waits for a solve's batch.
void RadiosityServiceImpl::SampleMetrics(ServiceSample* sample) const {
    std::vector<std::shared_ptr<Solve>> solves;
    {
        std::lock_guard lock(mu_);
        for (const auto& [n, s] : solves_) solves.push_back(s);
    }
    for (const auto& s : solves) {
        const Solve::Status status = s->GetStatus();
        ServiceSample::SolveFigures f;
        f.id = s->id();
        if (status.latest) {
            f.paths = status.latest->progress.solve.paths;
            f.rays = status.latest->progress.solve.rays +
                     status.latest->progress.solve.shadow_rays;
        }
        f.active = !IsFinal(status.state);
        sample->solves.push_back(std::move(f));
    }
    for (const auto& scene : scenes_.List()) {
        ++sample->scenes;
        sample->scene_bytes += scene->MemoryBytes();
    }
}

}  // namespace rad::service
