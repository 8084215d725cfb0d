#include "engine/solve_checkpoint.h"

#include <algorithm>
#include <cstdio>
#include <sstream>

namespace rad {
namespace {

std::string Hex(uint64_t h) {
    char s[17];
    std::snprintf(s, sizeof s, "%016llx", static_cast<unsigned long long>(h));
    return s;
}

template <typename T>
uint64_t HashOf(const std::vector<T>& v, uint64_t seed) {
    return CheckpointHash(
        std::string_view(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T)),
        seed);
}

// What the walks see of a scene: its geometry, which patch each triangle belongs to,
// and every patch's reflectance, emission and area.
uint64_t SceneHash(const Scene& scene) {
    uint64_t h = HashOf(scene.vertices(), scene.num_patches());
    std::vector<uint32_t> triangles;
    triangles.reserve(scene.triangles().size() * 4);
    for (size_t t = 0; t < scene.triangles().size(); ++t) {
        for (uint32_t v : scene.triangle_vertices(t)) triangles.push_back(v);
        triangles.push_back(scene.triangle_patches()[t]);
    }
    h = HashOf(triangles, h);
    std::vector<float> patches;
    patches.reserve(scene.num_patches() * 7);
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        for (int c = 0; c < 3; ++c) patches.push_back(scene.reflectance(i)[c]);
        for (int c = 0; c < 3; ++c) patches.push_back(scene.emission(i)[c]);
        patches.push_back(scene.area(i));
    }
    return HashOf(patches, h);
}

std::string Text(double v) {
    std::ostringstream s;
    s.precision(17);
    s << v;
    return s.str();
}

}  // namespace

Fingerprint FingerprintOf(const Scene& scene, const SolveOptions& o) {
    const WalkOptions& w = o.walk;
    std::string policy = o.policy.text;
    if (!o.policy.values.empty()) {
        policy += " (values " + Hex(HashOf(o.policy.values, 0)) + ")";
    }
    Fingerprint f = {
        {"scene", Hex(SceneHash(scene)) + " (" + std::to_string(scene.num_patches()) +
                      " patches)"},
        {"estimator", Name(w.estimator)},
        {"starts", Name(w.starts)},
        {"transition", Name(w.transition)},
        {"sampler", Name(w.sampler)},
        {"light sampling", w.light_sampling ? "on" : "off"},
        {"seed", std::to_string(w.seed)},
        {"policy", policy},
        {"clamp", o.clamp ? "on" : "off"},
        {"region", o.region.empty() ? "none" : o.region},
        {"path budget", std::to_string(o.stopping.max_paths)},
        {"batch paths", std::to_string(o.batch_paths)},
        {"batch growth", Text(o.batch_growth)},
        {"adaptive elements", o.adaptive.enabled ? "on" : "off"},
    };
    if (o.adaptive.enabled) {
        // What decides an adaptive solve's splits, and so where its later hits are
        // binned; only for adaptive solves, so that other solves' fingerprints are as
        // before. The target error ends the refinement too (ProgressiveSolve takes the
        // stopping rule's when the elements have none of their own).
        const AdaptiveOptions& a = o.adaptive;
        const double target =
            a.target_error > 0 ? a.target_error : o.stopping.target_relative_error;
        const Fingerprint more = {
            {"element budget", std::to_string(a.max_elements)},
            {"smallest element edge", Text(a.min_edge)},
            {"initial element edge", Text(a.initial_edge)},
            {"element target error", Text(target)},
            {"first refinement pass", std::to_string(a.first_pass_paths)},
            {"split gain", a.gain == AdaptiveOptions::Gain::kSmooth ? "smooth" : "flat"},
            {"split odds", Text(a.split_odds)},
            {"split all", a.split_all ? "on" : "off"},
        };
        f.insert(f.end(), more.begin(), more.end());
    }
    return f;
}

void WriteFingerprint(CheckpointWriter& out, const Fingerprint& f) {
    out.U64(f.size());
    for (const auto& [name, value] : f) {
        out.Str(name);
        out.Str(value);
    }
}

Fingerprint ReadFingerprint(CheckpointReader& in) {
    const uint64_t n = in.U64();
    if (n > in.left() / 16)
        in.Fail("its fingerprint lists " + std::to_string(n) + " fields");
    Fingerprint f;
    for (uint64_t k = 0; k < n; ++k) {
        std::string name = in.Str();
        f.emplace_back(std::move(name), in.Str());
    }
    return f;
}

void CheckFingerprint(const Fingerprint& saved, const Fingerprint& now,
                      const std::string& what) {
    std::string differs;
    auto add = [&](const std::string& text) {
        differs += (differs.empty() ? "" : "; ") + text;
    };
    // Entries by reference, not structured bindings: clang 14 cannot capture a binding.
    for (const auto& entry : now) {
        const std::string& name = entry.first;
        const std::string& value = entry.second;
        auto it = std::find_if(saved.begin(), saved.end(),
                               [&](const auto& f) { return f.first == name; });
        if (it == saved.end()) {
            add(name + " is not recorded there");
        } else if (it->second != value) {
            add(name + " is " + it->second + " there, " + value + " here");
        }
    }
    for (const auto& entry : saved) {
        const std::string& name = entry.first;
        const std::string& value = entry.second;
        auto it = std::find_if(now.begin(), now.end(),
                               [&](const auto& f) { return f.first == name; });
        if (it == now.end()) add(name + " (" + value + ") is not known here");
    }
    if (!differs.empty()) {
        ThrowInvalid("checkpoint " + what + " was written for another solve (" + differs +
                     "); resume it with the options it was started with, or remove it to "
                     "start afresh");
    }
}

std::string OfflineCheckpointBytes(const Fingerprint& fingerprint,
                                   const ProgressiveSolve& solve, double running_seconds,
                                   std::string buffer) {
    CheckpointWriter out = CheckpointWriter::ForSealing(std::move(buffer));
    WriteFingerprint(out, fingerprint);
    out.F64(running_seconds);
    solve.Save(out);
    return SealInPlace(CheckpointKind::kOfflineSolve, std::move(out));
}

RestoredSolve RestoreOfflineCheckpoint(std::string_view file, const std::string& what,
                                       const Fingerprint& fingerprint, const Scene& scene,
                                       const RayCaster& caster, SceneAnalysis& analysis,
                                       const SolveOptions& options) {
    CheckpointReader in(OpenCheckpoint(file, CheckpointKind::kOfflineSolve, what), what);
    CheckFingerprint(ReadFingerprint(in), fingerprint, what);
    RestoredSolve r;
    r.running_seconds = in.F64();
    if (!(r.running_seconds >= 0)) in.Fail("its running time is negative");
    r.solve = ProgressiveSolve::Restore(scene, caster, analysis, options, in);
    return r;
}

RestoredSolve RestoreOfflineCheckpoint(std::string_view file, const std::string& what,
                                       const Scene& scene, const RayCaster& caster,
                                       SceneAnalysis& analysis,
                                       const SolveOptions& options) {
    return RestoreOfflineCheckpoint(file, what, FingerprintOf(scene, options), scene,
                                    caster, analysis, options);
}

std::string SolveStateBytes(const ProgressiveSolve& solve) {
    CheckpointWriter out = CheckpointWriter::ForSealing();
    solve.Save(out);
    return SealInPlace(CheckpointKind::kSolveState, std::move(out));
}

std::unique_ptr<ProgressiveSolve> RestoreSolveState(
    std::string_view sealed, const std::string& what, const Scene& scene,
    const RayCaster& caster, SceneAnalysis& analysis, const SolveOptions& options) {
    CheckpointReader in(OpenCheckpoint(sealed, CheckpointKind::kSolveState, what), what);
    return ProgressiveSolve::Restore(scene, caster, analysis, options, in);
}

}  // namespace rad
