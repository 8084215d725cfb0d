#include "service/proto_convert.h"

#include <cmath>
#include <sstream>

#include "engine/error.h"
#include "engine/region.h"

namespace rad::service {
namespace {

std::string Number(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
}

void SetVec3(const rad::Vec3& v, pb::Vec3* out) {
    out->set_x(v.x);
    out->set_y(v.y);
    out->set_z(v.z);
}

pb::EventKind ToProto(EventKind k) {
    switch (k) {
        case EventKind::kStarted:
            return pb::EVENT_KIND_STARTED;
        case EventKind::kPolicyChanged:
            return pb::EVENT_KIND_POLICY_CHANGED;
        case EventKind::kStoppingChanged:
            return pb::EVENT_KIND_STOPPING_CHANGED;
        case EventKind::kPaused:
            return pb::EVENT_KIND_PAUSED;
        case EventKind::kResumed:
            return pb::EVENT_KIND_RESUMED;
        case EventKind::kFinished:
            return pb::EVENT_KIND_FINISHED;
        case EventKind::kWarning:
            return pb::EVENT_KIND_WARNING;
        case EventKind::kWalkChanged:
            return pb::EVENT_KIND_WALK_CHANGED;
        case EventKind::kPrediction:
            return pb::EVENT_KIND_PREDICTION;
    }
    return pb::EVENT_KIND_UNSPECIFIED;
}

pb::Sampler ToProto(rad::Sampler s) {
    return s == rad::Sampler::kRqmc     ? pb::SAMPLER_RQMC
           : s == rad::Sampler::kRandom ? pb::SAMPLER_RANDOM
                                        : pb::SAMPLER_UNSPECIFIED;
}

pb::Estimator ToProto(rad::Estimator e) {
    return e == rad::Estimator::kShooting ? pb::ESTIMATOR_SHOOTING
                                          : pb::ESTIMATOR_GATHERING;
}

pb::Prediction::State ToProto(PredictionReport::State s) {
    switch (s) {
        case PredictionReport::State::kNotAsked:
            return pb::Prediction::STATE_UNSPECIFIED;
        case PredictionReport::State::kPending:
            return pb::Prediction::STATE_PENDING;
        case PredictionReport::State::kReady:
            return pb::Prediction::STATE_READY;
        case PredictionReport::State::kUnavailable:
            return pb::Prediction::STATE_UNAVAILABLE;
    }
    return pb::Prediction::STATE_UNSPECIFIED;
}

void ToProto(const PredictionReport& r, pb::Prediction* out) {
    out->set_state(ToProto(r.state));
    out->set_policy_epoch(r.epoch);
    out->set_note(r.note);
    if (r.state != PredictionReport::State::kReady) return;
    out->set_rho(r.rho);
    out->set_rho_fourth(r.rho_fourth);
    out->set_ratio_ave(r.ratio_ave);
    out->set_cost(r.cost);
    out->set_area_variance(r.area_variance.Sum() / 3);
    for (int c = 0; c < 3; ++c) out->add_area_variance_rgb(r.area_variance[c]);
    out->set_efficiency(r.efficiency);
    out->set_seconds(r.seconds);
}

// The engine's parsers name no field, so the field is put in front of their message.
rad::Region ParseRegionField(const char* field, const std::string& text,
                             const rad::Scene& scene) {
    try {
        return rad::ParseRegion(scene, text);
    } catch (const rad::Error& e) {
        throw rad::Error(e.code(), std::string(field) + ": " + e.what());
    }
}

}  // namespace

void CheckStoppingValue(const char* field, double value) {
    if (!std::isfinite(value) || value < 0) {
        ThrowInvalid(std::string(field) +
                     " must be a finite number >= 0 (0 = none), got " + Number(value));
    }
}

void CheckAdaptiveWalk(const pb::WalkChange& w) {
    // The engine would drop such a change at the boundary with a warning; refusing it
    // here tells the client at once.
    const char* why =
        ": this solve refines adaptive elements, which need shooting with continuous "
        "transitions";
    if (w.estimator() == pb::ESTIMATOR_GATHERING)
        ThrowInvalid(std::string("walk.estimator gathering") + why);
    if (w.transition() == pb::TRANSITION_DISCRETE)
        ThrowInvalid(std::string("walk.transition discrete") + why);
    if (w.has_light_sampling() && w.light_sampling())
        ThrowInvalid(std::string("walk.light_sampling (gathering's)") + why);
}

WalkRequest WalkRequestFromProto(const pb::WalkChange& w, const rad::Scene& scene) {
    WalkRequest r;
    if (w.has_light_sampling()) {
        r.light_sampling = w.light_sampling();
        if (w.light_sampling() && w.estimator() == pb::ESTIMATOR_SHOOTING) {
            ThrowInvalid(
                "walk.light_sampling is for the gathering estimator only, not "
                "shooting");
        }
    }
    switch (w.estimator()) {
        case pb::ESTIMATOR_UNSPECIFIED:
            break;
        case pb::ESTIMATOR_SHOOTING:
            r.estimator = rad::Estimator::kShooting;
            break;
        case pb::ESTIMATOR_GATHERING:
            r.estimator = rad::Estimator::kGathering;
            break;
        default:
            ThrowInvalid("walk.estimator: unknown value " +
                         std::to_string(w.estimator()));
    }
    switch (w.starts()) {
        case pb::STARTS_UNSPECIFIED:
            break;
        case pb::STARTS_UNIFORM:
            r.starts = rad::Starts::kUniform;
            break;
        case pb::STARTS_AREA:
            r.starts = rad::Starts::kArea;
            break;
        default:
            ThrowInvalid("walk.starts: unknown value " + std::to_string(w.starts()));
    }
    switch (w.transition()) {
        case pb::TRANSITION_UNSPECIFIED:
            break;
        case pb::TRANSITION_DISCRETE:
            r.transition = rad::Transition::kDiscrete;
            break;
        case pb::TRANSITION_CONTINUOUS:
            r.transition = rad::Transition::kContinuous;
            break;
        default:
            ThrowInvalid("walk.transition: unknown value " +
                         std::to_string(w.transition()));
    }
    if (w.has_region()) {
        r.region = w.region().empty()
                       ? rad::Region()
                       : ParseRegionField("walk.region", w.region(), scene);
    }
    return r;
}

void SetRegion(const std::string& region, const rad::Scene& scene, SolveSettings* s) {
    if (region.empty()) return;
    rad::Region r = ParseRegionField("options.region", region, scene);
    s->region_text = r.text;  // validated here; the solve core parses it again
}

namespace {

// SolveOptions.adaptive, validated, with its defaults filled in.
rad::AdaptiveOptions AdaptiveFromProto(const pb::AdaptiveElements& a,
                                       const rad::WalkOptions& walk, size_t max_patches) {
    rad::AdaptiveOptions r;
    if (!a.enabled()) {
        if (a.max_elements() != 0 || a.min_edge() != 0 || a.initial_edge() != 0 ||
            a.target_error() != 0) {
            ThrowInvalid(
                "options.adaptive: its fields are set but not options.adaptive.enabled; "
                "set enabled to solve on adaptive elements");
        }
        return r;
    }
    if (walk.estimator != rad::Estimator::kShooting) {
        ThrowInvalid(
            "options.adaptive needs options.estimator shooting (not gathering): hits are "
            "binned into the elements where they land");
    }
    if (walk.transition != rad::Transition::kContinuous) {
        ThrowInvalid(
            "options.adaptive needs options.transition continuous (not discrete): a "
            "discrete walk leaves from a uniform point of the patch, which no element "
            "can bin");
    }
    auto length = [](const char* field, double v, const char* zero) {
        if (!std::isfinite(v) || v < 0) {
            ThrowInvalid(std::string("options.adaptive.") + field +
                         " must be a finite number >= 0 (0 = " + zero + "), got " +
                         Number(v));
        }
        return v;
    };
    r.enabled = true;
    r.min_edge = length("min_edge", a.min_edge(), "1/256 of the scene's diagonal");
    r.initial_edge =
        length("initial_edge", a.initial_edge(), "each patch's shorter side");
    r.target_error =
        length("target_error", a.target_error(), "the stopping rule's target");
    // Leaves are the unknowns of an adaptive solve, as patches are of the others.
    r.max_elements =
        std::min<uint64_t>(a.max_elements() ? a.max_elements() : 10'000, max_patches);
    return r;
}

}  // namespace

StoppingRule StoppingFromProto(const pb::StoppingRule& s) {
    CheckStoppingValue("stopping.max_seconds", s.max_seconds());
    CheckStoppingValue("stopping.target_relative_error", s.target_relative_error());
    StoppingRule r;
    r.max_paths = s.max_paths();
    r.max_seconds = s.max_seconds();
    r.target_relative_error = s.target_relative_error();
    return r;
}

SolveSettings SettingsFromProto(const pb::SolveOptions& o,
                                const pb::StoppingRule& stopping, bool start_paused,
                                size_t max_patches) {
    SolveSettings s;
    switch (o.estimator()) {
        case pb::ESTIMATOR_UNSPECIFIED:
        case pb::ESTIMATOR_SHOOTING:
            s.walk.estimator = rad::Estimator::kShooting;
            break;
        case pb::ESTIMATOR_GATHERING:
            s.walk.estimator = rad::Estimator::kGathering;
            break;
        default:
            ThrowInvalid("options.estimator: unknown value " +
                         std::to_string(o.estimator()));
    }
    switch (o.starts()) {
        case pb::STARTS_UNSPECIFIED:
        case pb::STARTS_UNIFORM:
            s.walk.starts = rad::Starts::kUniform;
            break;
        case pb::STARTS_AREA:
            s.walk.starts = rad::Starts::kArea;
            break;
        default:
            ThrowInvalid("options.starts: unknown value " + std::to_string(o.starts()));
    }
    switch (o.transition()) {
        case pb::TRANSITION_UNSPECIFIED:
            // Adaptive elements need continuous transitions, so that is what an adaptive
            // request leaves unsaid (as `--adaptive` without `--transition`).
            s.walk.transition = o.adaptive().enabled() ? rad::Transition::kContinuous
                                                       : rad::Transition::kDiscrete;
            break;
        case pb::TRANSITION_DISCRETE:
            s.walk.transition = rad::Transition::kDiscrete;
            break;
        case pb::TRANSITION_CONTINUOUS:
            s.walk.transition = rad::Transition::kContinuous;
            break;
        default:
            ThrowInvalid("options.transition: unknown value " +
                         std::to_string(o.transition()));
    }
    switch (o.sampler()) {
        case pb::SAMPLER_UNSPECIFIED:
            s.walk.sampler = rad::Sampler::kAuto;
            break;
        case pb::SAMPLER_RANDOM:
            s.walk.sampler = rad::Sampler::kRandom;
            break;
        case pb::SAMPLER_RQMC:
            if (s.walk.estimator != rad::Estimator::kShooting) {
                ThrowInvalid(
                    "options.sampler: rqmc is for shooting only (a gathering path's "
                    "sequence would have to be its start patch's own); use "
                    "SAMPLER_RANDOM or leave it unset");
            }
            s.walk.sampler = rad::Sampler::kRqmc;
            break;
        default:
            ThrowInvalid("options.sampler: unknown value " + std::to_string(o.sampler()));
    }
    s.walk.light_sampling = o.light_sampling();
    if (s.walk.light_sampling && s.walk.estimator != rad::Estimator::kGathering) {
        ThrowInvalid(
            "options.light_sampling is for the gathering estimator only, not shooting");
    }
    s.walk.seed = o.has_seed() ? o.seed() : 1;
    if (o.batch_paths() > kMaxBatchPaths) {
        ThrowInvalid("options.batch_paths " + std::to_string(o.batch_paths()) +
                     " is above the limit " + std::to_string(kMaxBatchPaths) +
                     " (0 = automatic)");
    }
    s.batch_paths = o.batch_paths();
    if (o.threads() > 1024) {
        ThrowInvalid("options.threads " + std::to_string(o.threads()) +
                     " is out of range (0 = fair share, at most 1024)");
    }
    s.threads = int(o.threads());
    s.stopping = StoppingFromProto(stopping);
    s.start_paused = start_paused;
    const pb::SurvivalPolicy& p = o.policy();
    s.no_clamp = p.no_clamp();
    s.adaptive = AdaptiveFromProto(o.adaptive(), s.walk, max_patches);
    return s;
}

PolicyRequest PolicyFromProto(const pb::SurvivalPolicy& p, const rad::Scene& scene) {
    rad::PolicySpec spec;
    if (p.alpha_size() > 0) {
        if (!p.spec().empty()) {
            ThrowInvalid("policy: give either spec ('" + p.spec() +
                         "') or a per-patch alpha array, not both");
        }
        spec.kind = rad::PolicySpec::Kind::kArray;
        spec.values.assign(p.alpha().begin(), p.alpha().end());
        spec.text = p.label().empty() ? "per-patch alpha" : p.label();
    } else {
        spec = rad::PolicySpec::Parse(p.spec().empty() ? "reflectance" : p.spec());
        if (spec.kind == rad::PolicySpec::Kind::kFile ||
            (spec.kind == rad::PolicySpec::Kind::kRadiosityDriven &&
             !spec.path.empty())) {
            ThrowInvalid(
                "policy '" + p.spec() +
                "': the server reads no client files; send the values as the "
                "policy's alpha array (`radiosity` does this for --policy file:PATH)");
        }
    }
    PolicyRequest request;
    request.clamp = !p.no_clamp();
    // What needs no large computation fails here, before the request is accepted; the
    // solve evaluates the policy where it applies.
    rad::ProgressiveSolve::ValidatePolicy(scene, spec, request.clamp);
    request.spec = std::move(spec);
    return request;
}

namespace {

// What a SceneInfo says of the scene itself.
void SceneFacts(const rad::Scene& s, pb::SceneInfo* out) {
    out->set_name(s.name());
    out->set_patch_count(s.num_patches());
    out->set_face_count(s.num_faces());
    out->set_triangle_count(s.triangles().size());
    out->set_emitter_count(s.emitters().size());
    out->set_total_area(s.total_area());
    SetVec3(s.bounds_min(), out->mutable_bounds_min());
    SetVec3(s.bounds_max(), out->mutable_bounds_max());
    const rad::RgbD power = s.total_power();
    for (int c = 0; c < 3; ++c) out->add_total_power(power[c]);
    out->set_dropped_faces(s.dropped_faces());
    for (const std::string& w : s.warnings()) out->add_warnings(w);
}

}  // namespace

void ToProto(const LoadedScene& loaded, pb::SceneInfo* out) {
    SceneFacts(loaded.scene, out);
    out->set_scene_id(loaded.id);
    out->set_max_edge(loaded.max_edge);
    out->set_memory_bytes(loaded.MemoryBytes());
    out->set_solves(uint32_t(std::max(0, loaded.solves.load())));
    out->set_load_seconds(loaded.load_seconds);
}

pb::SolveState ToProto(SolveState state) {
    switch (state) {
        case SolveState::kRunning:
            return pb::SOLVE_STATE_RUNNING;
        case SolveState::kPaused:
            return pb::SOLVE_STATE_PAUSED;
        case SolveState::kDone:
            return pb::SOLVE_STATE_DONE;
        case SolveState::kCancelled:
            return pb::SOLVE_STATE_CANCELLED;
        case SolveState::kFailed:
            return pb::SOLVE_STATE_FAILED;
    }
    return pb::SOLVE_STATE_UNSPECIFIED;
}

void ToProto(const Progress& progress, pb::Progress* out) {
    const rad::SolveProgress& p = progress.solve;
    out->set_batch_index(p.batch_index);
    out->set_paths(p.paths);
    out->set_rays(p.rays);
    out->set_shadow_rays(p.shadow_rays);
    out->set_elapsed_seconds(p.elapsed_seconds);
    const double t = p.elapsed_seconds;
    out->set_rays_per_second(p.rays_per_second());
    out->set_paths_per_second(t > 0 ? p.paths / t : 0);
    out->set_mean_path_length(p.mean_path_length);
    out->set_escaped_rays(p.escaped_rays);
    out->set_back_face_hits(p.back_face_hits);
    out->set_truncated_paths(p.truncated_paths);
    out->set_relative_standard_error(p.relative_error);
    out->set_eta_seconds(p.eta_seconds);
    out->set_policy(p.policy);
    out->set_ratio_ave(p.ratio_ave);
    out->set_policy_epoch(p.policy_epoch);
    out->set_threads(progress.threads);
    out->set_snapshot_unix_nanos(progress.unix_nanos);
    out->set_rho(p.variance.rho);
    out->set_rho_fourth(p.variance.rho_fourth);
    out->set_rho_estimated(p.variance.estimated);
    out->set_variance_unreliable(p.variance.unreliable);
    out->set_variance_warning(p.variance.warning);
    out->set_variance_pending(p.variance.pending);
    out->set_biased(p.biased);
    out->set_estimator(ToProto(p.walk.estimator));
    out->set_sampler(ToProto(rad::Resolved(p.walk)));
    out->set_light_sampling(p.walk.light_sampling);
    out->set_walk(p.walk_text);
    out->set_region(p.region);
    out->set_region_patches(p.region_patches);
    out->set_region_relative_standard_error(p.region_relative_error);
    if (progress.prediction.state != PredictionReport::State::kNotAsked) {
        ToProto(progress.prediction, out->mutable_prediction());
    }
    out->set_epoch_paths(p.epoch_paths);
    out->set_observed_area_variance(progress.observed_area_variance);
    out->set_observed_cost(progress.observed_cost);
    out->set_elements(p.elements);
    out->set_leaves(p.leaves);
    out->set_refinement_passes(p.refinement_passes);
}

void ToProto(const SolveEvent& e, pb::SolveEvent* out) {
    out->set_sequence(e.sequence);
    out->set_kind(ToProto(e.kind));
    out->set_batch_index(e.batch_index);
    out->set_paths(e.paths);
    out->set_policy_epoch(e.policy_epoch);
    out->set_description(e.description);
}

void ToProto(const Solve& solve, bool with_events, pb::SolveStatus* out) {
    const Solve::Status st = solve.GetStatus();
    const SolveSettings& s = solve.settings();
    out->set_solve_id(solve.id());
    out->set_scene_id(solve.scene().id);
    out->set_state(ToProto(st.state));
    pb::SolveOptions* o = out->mutable_options();
    o->set_estimator(ToProto(s.walk.estimator));
    o->set_starts(s.walk.starts == rad::Starts::kUniform ? pb::STARTS_UNIFORM
                                                         : pb::STARTS_AREA);
    o->set_transition(s.walk.transition == rad::Transition::kDiscrete
                          ? pb::TRANSITION_DISCRETE
                          : pb::TRANSITION_CONTINUOUS);
    o->mutable_policy()->set_spec(s.policy.text);
    o->mutable_policy()->set_no_clamp(s.no_clamp);
    o->set_sampler(ToProto(s.walk.sampler));
    o->set_light_sampling(s.walk.light_sampling);
    o->set_seed(s.walk.seed);
    o->set_batch_paths(s.batch_paths);
    o->set_threads(uint32_t(s.threads));
    o->set_region(s.region_text);
    if (s.adaptive.enabled) {
        pb::AdaptiveElements* a = o->mutable_adaptive();
        a->set_enabled(true);
        a->set_max_elements(s.adaptive.max_elements);
        a->set_min_edge(s.adaptive.min_edge);
        a->set_initial_edge(s.adaptive.initial_edge);
        a->set_target_error(s.adaptive.target_error);
    }
    out->mutable_stopping()->set_max_paths(st.stopping.max_paths);
    out->mutable_stopping()->set_max_seconds(st.stopping.max_seconds);
    out->mutable_stopping()->set_target_relative_error(st.stopping.target_relative_error);
    if (st.latest) {
        ToProto(st.latest->progress, out->mutable_progress());
        out->set_stop_reason(st.latest->stop_reason);
        if (with_events && st.latest->events) {
            for (const SolveEvent& e : *st.latest->events) ToProto(e, out->add_events());
        }
    }
    for (const std::string& w : st.warnings) out->add_warnings(w);
    out->set_patch_count(solve.solve_scene().num_patches());
    if (const GroupedScene* g = solve.grouped()) {
        pb::SceneInfo* info = out->mutable_grouped_scene();
        SceneFacts(g->grouping.scene, info);
        info->set_scene_id(solve.scene().id);
        info->set_memory_bytes(g->MemoryBytes());
        info->set_load_seconds(g->build_seconds);
    }
}

Selection SelectionFromProto(const pb::PatchSelection& p, uint32_t per_message,
                             size_t num_patches) {
    if (per_message > kMaxPatchesPerMessage) {
        ThrowInvalid("max_patches_per_message " + std::to_string(per_message) +
                     " is above the limit " + std::to_string(kMaxPatchesPerMessage));
    }
    Selection s;
    s.per_message = per_message ? per_message : kDefaultPatchesPerMessage;
    s.none = p.none();
    if (s.none) return s;
    if (p.indices_size() > 0) {
        s.indices.assign(p.indices().begin(), p.indices().end());
        for (uint32_t i : s.indices) {
            if (i >= num_patches) {
                ThrowInvalid("patches.indices: patch " + std::to_string(i) +
                             " does not exist (the scene has " +
                             std::to_string(num_patches) + " patches)");
            }
        }
        return s;
    }
    if (p.first() >= num_patches ||
        (p.count() > 0 && p.count() > num_patches - p.first())) {
        ThrowInvalid("patches: range first " + std::to_string(p.first()) + ", count " +
                     std::to_string(p.count()) + " is outside the scene's " +
                     std::to_string(num_patches) + " patches");
    }
    s.first = p.first();
    s.count = p.count() ? p.count() : num_patches - p.first();
    return s;
}

UpdatePlan PlanUpdate(const Snapshot& snap, const Selection& sel,
                      uint32_t elements_sent) {
    UpdatePlan plan;
    const uint64_t per = sel.per_message;
    plan.has_patches = snap.results && !sel.none;
    if (plan.has_patches) plan.patch_parts = uint32_t((sel.size() + per - 1) / per);
    if (!snap.mesh || sel.none) return plan;
    const MeshView& mesh = *snap.mesh;
    plan.first_element = elements_sent;
    uint64_t weight = 0;
    for (uint32_t e = elements_sent; e < mesh.size(); ++e) {
        const uint64_t w = 2 + mesh.at(e).polygon.size();
        if (weight > 0 && weight + w > per) {
            plan.element_ends.push_back(e);
            weight = 0;
        }
        weight += w;
    }
    if (weight > 0) plan.element_ends.push_back(uint32_t(mesh.size()));
    plan.has_leaf_values = snap.element_results != nullptr;
    if (plan.has_leaf_values) {
        plan.leaf_parts = uint32_t((mesh.leaves.size() + per - 1) / per);
    }
    return plan;
}

namespace {

void AddElements(const MeshView& mesh, uint32_t begin, uint32_t end,
                 pb::SolveUpdate* out) {
    out->mutable_elements()->Reserve(int(end - begin));
    for (uint32_t id = begin; id < end; ++id) {
        const ElementGeometry& g = mesh.at(id);
        pb::Element* e = out->add_elements();
        e->set_id(id);
        if (g.parent != rad::Element::kNone) e->set_parent(g.parent);
        e->set_patch(g.patch);
        e->set_level(g.level);
        e->set_area(g.area);
        auto* polygon = e->mutable_polygon();
        polygon->Reserve(int(3 * g.polygon.size()));
        for (const rad::Vec3& v : g.polygon) {
            polygon->AddAlreadyReserved(v.x);
            polygon->AddAlreadyReserved(v.y);
            polygon->AddAlreadyReserved(v.z);
        }
    }
}

void AddLeafValues(const Snapshot& snap, uint64_t begin, uint64_t end,
                   pb::SolveUpdate* out) {
    const std::vector<uint32_t>& leaves = snap.mesh->leaves;
    const std::vector<rad::PatchResult>& r = *snap.element_results;
    out->set_leaf_offset(begin);
    auto* ids = out->mutable_leaf_ids();
    auto* b = out->mutable_leaf_radiosity();
    auto* v = out->mutable_leaf_variance();
    ids->Reserve(int(end - begin));
    b->Reserve(int(3 * (end - begin)));
    v->Reserve(int(3 * (end - begin)));
    for (uint64_t k = begin; k < end; ++k) {
        const uint32_t e = leaves[k];
        ids->AddAlreadyReserved(e);
        for (int c = 0; c < 3; ++c) b->AddAlreadyReserved(r[e].radiosity[c]);
        for (int c = 0; c < 3; ++c) v->AddAlreadyReserved(r[e].variance[c]);
    }
}

}  // namespace

void FillUpdate(const std::string& solve_id, const Snapshot& snap, const Selection& sel,
                const UpdatePlan& plan, uint32_t part, uint32_t events_sent,
                pb::SolveUpdate* out) {
    out->Clear();
    out->set_solve_id(solve_id);
    out->set_state(ToProto(snap.state));
    out->set_snapshot(snap.sequence);
    ToProto(snap.progress, out->mutable_progress());
    out->set_stop_reason(snap.stop_reason);
    if (part == 0 && snap.events) {
        for (const SolveEvent& e : *snap.events) {
            if (e.sequence > events_sent) ToProto(e, out->add_events());
        }
    }
    out->set_part_index(part);
    out->set_part_count(plan.parts());
    out->set_has_patches(plan.has_patches);
    out->set_has_leaf_values(plan.has_leaf_values);
    if (part >= plan.patch_parts) {
        const uint32_t k = part - plan.patch_parts;
        const uint32_t element_parts = uint32_t(plan.element_ends.size());
        if (k < element_parts) {
            AddElements(*snap.mesh,
                        k == 0 ? plan.first_element : plan.element_ends[k - 1],
                        plan.element_ends[k], out);
        } else if (k - element_parts < plan.leaf_parts) {
            const uint64_t begin = uint64_t(k - element_parts) * sel.per_message;
            AddLeafValues(
                snap, begin,
                std::min<uint64_t>(snap.mesh->leaves.size(), begin + sel.per_message),
                out);
        }
        return;
    }
    const std::vector<rad::PatchResult>& r = *snap.results;
    const uint64_t begin = uint64_t(part) * sel.per_message;
    const uint64_t end = std::min<uint64_t>(sel.size(), begin + sel.per_message);
    out->set_selection_offset(begin);
    auto* b = out->mutable_radiosity();
    auto* v = out->mutable_variance();
    auto* n = out->mutable_paths();
    b->Reserve(int(3 * (end - begin)));
    v->Reserve(int(3 * (end - begin)));
    if (snap.paths) n->Reserve(int(end - begin));
    auto add = [&](uint64_t patch) {
        const rad::PatchResult& pr = r[patch];
        for (int c = 0; c < 3; ++c) b->AddAlreadyReserved(pr.radiosity[c]);
        for (int c = 0; c < 3; ++c) v->AddAlreadyReserved(pr.variance[c]);
        if (snap.paths) n->AddAlreadyReserved((*snap.paths)[patch]);
    };
    if (sel.indices.empty()) {
        out->set_first_patch(sel.first + begin);
        for (uint64_t k = begin; k < end; ++k) add(sel.first + k);
    } else {
        out->mutable_patch_indices()->Reserve(int(end - begin));
        for (uint64_t k = begin; k < end; ++k) {
            out->add_patch_indices(sel.indices[k]);
            add(sel.indices[k]);
        }
    }
}

}  // namespace rad::service
