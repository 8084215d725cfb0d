#include "client/summary.h"

#include "client/console.h"
#include "engine/accumulator.h"

namespace rad::cli {
namespace {

// "rqmc (8 randomizations)" or "random".
std::string SamplerText(const rad::WalkOptions& walk) {
    if (rad::Resolved(walk) != rad::Sampler::kRqmc) return "random";
    return "rqmc (" + std::to_string(rad::kRqmcReplicates) + " randomizations)";
}

}  // namespace

std::string VerdictText(const rad::VarianceVerdict& v) {
    if (v.pending) return "pending (the variance check has not finished)";
    const char* verdict = !v.variance_exists()
                              ? "INFINITE (reported variance meaningless)"
                          : !v.estimate_reliable() ? "UNRELIABLE"
                                                   : "ok";
    char buf[200];
    std::snprintf(buf, sizeof buf, "%s (rho %.4g, fourth-moment rho %.4g, %s)", verdict,
                  v.rho, v.rho_fourth, v.estimated ? "estimated" : "bounds");
    return buf;
}

void PrintSummary(FILE* out, const SceneLine& scene, const rad::SolveProgress& p,
                  double total_seconds) {
    std::fprintf(
        out,
        "scene %s: %llu patches from %llu faces, %llu emitters\n"
        "estimator %s%s, transition %s, sampler %s, policy %s\n"
        "paths %llu, rays %llu, mean path length %.4f rays, escaped rays %llu (%.3g), "
        "back-face hits %llu, truncated paths %llu\n"
        "(R^2/alpha)_ave %.4f, relative standard error %.4g, variance %s\n"
        "wall time %.3f s (walks), %.3f s (total), %s rays/s\n",
        scene.name.c_str(), (unsigned long long)scene.patches,
        (unsigned long long)scene.faces, (unsigned long long)scene.emitters,
        rad::Name(p.walk.estimator), p.walk.light_sampling ? " with light sampling" : "",
        rad::Name(p.walk.transition), SamplerText(p.walk).c_str(), p.policy.c_str(),
        (unsigned long long)p.paths, (unsigned long long)p.rays, p.mean_path_length,
        (unsigned long long)p.escaped_rays,
        p.rays ? double(p.escaped_rays) / p.rays : 0.0,
        (unsigned long long)p.back_face_hits, (unsigned long long)p.truncated_paths,
        p.ratio_ave, p.relative_error, VerdictText(p.variance).c_str(), p.elapsed_seconds,
        total_seconds, Human(p.rays_per_second()).c_str());
    if (p.shadow_rays > 0) {
        // rays/s above counts them too.
        std::fprintf(out, "shadow rays %llu (%.4f per path)\n",
                     (unsigned long long)p.shadow_rays,
                     p.paths ? double(p.shadow_rays) / p.paths : 0.0);
    }
    if (p.leaves > 0) {
        std::fprintf(out,
                     "adaptive elements: %llu leaves (%llu elements made), %u refinement "
                     "passes\n",
                     (unsigned long long)p.leaves, (unsigned long long)p.elements,
                     p.refinement_passes);
    }
    if (p.biased) Warn("the reported B is biased low by the length cap");
    const rad::VarianceVerdict& v = p.variance;
    if (v.unreliable && v.variance_exists() && v.estimate_reliable()) {
        Warn(v.warning);  // an earlier epoch's, not the policy in force's
    }
    if (!p.region.empty()) {
        std::fprintf(out, "region %s: %llu patches, relative standard error %.4g\n",
                     p.region.c_str(), (unsigned long long)p.region_patches,
                     p.region_relative_error);
    }
}

}  // namespace rad::cli
