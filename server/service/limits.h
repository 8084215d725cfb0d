// File: limits.h
// What one server allows, set by radiosity-server's flags. Requests past a limit fail
// with RESOURCE_EXHAUSTED and a message naming the limit and the flag that sets it.
#pragma once

#include <cstddef>
#include <cstdint>

namespace rad::service {

struct Limits {
    uint64_t max_scene_bytes = 256ull << 20;    // OBJ + MTL bytes of one upload
    // Bytes held by all uploads in progress together, so that many open uploads cannot
    // take many times --max-scene-bytes.
    uint64_t max_upload_bytes_in_flight = 512ull << 20;
    // An upload that sends nothing for this long ends DEADLINE_EXCEEDED and gives back
    // what it holds (a client that opened one and went quiet holds no memory for ever).
    double upload_idle_seconds = 30;
    // Uploads one connection (gRPC peer) may have open at once.
    size_t max_uploads_per_connection = 4;
    size_t max_patches = 2'000'000;             // patches of one scene, after subdivision
    size_t max_scenes = 64;                     // scenes loaded at once
    size_t max_active_solves = 8;               // running or paused solves at once
    size_t max_finished_solves = 32;            // finished solves kept (oldest dropped)
    size_t max_form_factor_bytes = 1ull << 30;  // sparse form factors of one scene
    // Largest scene a solve may ask to predict for (StartSolveRequest.predict): the
    // shooting prediction plays 2000 walks per patch on the sparse F, which takes about
    // a second per thousand patches of a worker, after the form factors.
    size_t max_predict_patches = 10'000;
    int threads = 0;  // worker threads for all solves; 0 = all
};

}  // namespace rad::service
