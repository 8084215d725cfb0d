// File: proto_convert.h
// Between the API's messages and the service's own types. Conversions from requests
// validate as they go and throw rad::Error (INVALID_ARGUMENT) naming the field that is
// wrong, so that handlers only have to pass the error on.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/scene.h"
#include "engine/survival.h"
#include "radiosity/v1/radiosity.pb.h"
#include "service/scene_store.h"
#include "service/snapshot.h"
#include "service/solve.h"

namespace rad::service {

namespace pb = ::radiosity::v1;

// Largest number of patches one SolveUpdate carries, and the default. At 48 bytes of
// values, up to 5 of index and (below 2^42 paths) 6 of path count per patch, 65536
// patches stay below gRPC's default 4 MiB message limit, so no client has to raise it,
// however large the scene.
inline constexpr uint32_t kMaxPatchesPerMessage = 65536;
inline constexpr uint32_t kDefaultPatchesPerMessage = 32768;
// Largest batch a client may ask for (a batch is the unit of refinement and of updates).
inline constexpr uint64_t kMaxBatchPaths = uint64_t(1) << 32;

// `max_patches`: the server's patch limit, which also bounds an adaptive solve's leaves.
SolveSettings SettingsFromProto(const pb::SolveOptions& options,
                                const pb::StoppingRule& stopping, bool start_paused,
                                size_t max_patches);
StoppingRule StoppingFromProto(const pb::StoppingRule& stopping);
void CheckStoppingValue(const char* field, double value);
// A policy request validated on `scene` (what can be checked without large
// computations: the solve evaluates it where it applies).
PolicyRequest PolicyFromProto(const pb::SurvivalPolicy& policy, const rad::Scene& scene);

// A walk change, with its region parsed on `scene`; throws INVALID_ARGUMENT naming the
// field.
WalkRequest WalkRequestFromProto(const pb::WalkChange& walk, const rad::Scene& scene);
// For a solve that refines adaptive elements: throws INVALID_ARGUMENT naming the field of
// a change away from shooting with continuous transitions.
void CheckAdaptiveWalk(const pb::WalkChange& walk);
// SolveOptions.region validated on `scene` (naming the field) into `settings`.
void SetRegion(const std::string& region, const rad::Scene& scene,
               SolveSettings* settings);

void ToProto(const LoadedScene& scene, pb::SceneInfo* out);
void ToProto(const Solve& solve, bool with_events, pb::SolveStatus* out);
void ToProto(const Progress& progress, pb::Progress* out);
void ToProto(const SolveEvent& event, pb::SolveEvent* out);
pb::SolveState ToProto(SolveState state);

// Which patches a stream carries, validated against the scene.
struct Selection {
    bool none = false;
    uint64_t first = 0, count = 0;  // a range, when `indices` is empty
    std::vector<uint32_t> indices;
    uint32_t per_message = kDefaultPatchesPerMessage;

    uint64_t size() const { return none ? 0 : indices.empty() ? count : indices.size(); }
};
Selection SelectionFromProto(const pb::PatchSelection& patches, uint32_t per_message,
                             size_t num_patches);

// How one snapshot goes out on one stream: its parts, in order, per-patch values first,
// then the elements the stream has not sent yet (an adaptive solve's), then the values on
// the leaves. A part carries one kind; a snapshot with nothing of them takes one part.
struct UpdatePlan {
    bool has_patches = false, has_leaf_values = false;
    uint32_t patch_parts = 0;
    // The elements sent, first_element .. element_ends.back() - 1; part k of them ends
    // before element_ends[k]. An element weighs 2 + its polygon's vertices, and a part
    // holds at most per_message of weight (but at least one element).
    uint32_t first_element = 0;
    std::vector<uint32_t> element_ends;
    uint32_t leaf_parts = 0;
    uint32_t parts() const {
        return std::max<uint32_t>(
            1, patch_parts + uint32_t(element_ends.size()) + leaf_parts);
    }
};
// `elements_sent`: the elements the stream has sent in earlier snapshots.
UpdatePlan PlanUpdate(const Snapshot& snapshot, const Selection& selection,
                      uint32_t elements_sent);

// Part `part` of `snapshot` as `plan` cuts it for a stream with `selection`: progress and
// state in every part, events newer than `events_sent` in part 0 only.
void FillUpdate(const std::string& solve_id, const Snapshot& snapshot,
                const Selection& selection, const UpdatePlan& plan, uint32_t part,
                uint32_t events_sent, pb::SolveUpdate* out);

}  // namespace rad::service
