// File: view_command.cc
// The bridge of `radiosity view` (view_command.h): one thread follows WatchSolve and
// keeps the newest state as ready-made JSON, httplib's threads serve it and the page, and
// the main thread waits for SIGINT/SIGTERM to stop both.
//
// Geometry: the API has no geometry call, so the patch polygons come from the solve's PLY
// export (ExportResult, every patch one polygon of its own vertices, face i = patch i),
// read once at start. Colours: the tone map of `--png` and the PLY (rad::Exposure,
// rad::ToSrgb8). Exposure needs the emitters, which the stream does not name, so the
// bridge takes the server's own exposure from the "exposure" comment of the PLY export's
// header (its first chunk; the rest of the stream is cancelled), at most twice a second,
// and applies it to the B of each snapshot.
//
// Adaptive solves: the geometry is the leaf mesh, which grows while the solve runs, so it
// comes from the stream instead (SnapshotAssembler keeps every element sent so far; a
// snapshot's leaf ids pick the polygons). Whenever the leaves change, /scene becomes
// their polygons under a new mesh version, which /state names, so that the page fetches
// it again; each leaf is one flat colour of its own B (the PNG's --flat picture, not its
// smooth one), under the exposure of the server's adaptive PLY header.
#include "client/view_command.h"

#include <httplib.h>
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include "client/remote_client.h"
#include "client/remote_commands.h"
#include "client/remote_watch.h"
#include "client/solve_flags.h"
#include "engine/error.h"
#include "engine/output.h"

namespace rad::cli {

namespace {

using Clock = std::chrono::steady_clock;

// ---------------------------------------------------------------------------------------
// JSON, written by hand: the bridge sends numbers, arrays of them and a few strings.

std::string JsonString(const std::string& s) {
    std::string out = "\"";
    for (const char ch : s) {
        const auto c = static_cast<unsigned char>(ch);
        if (c == '"' || c == '\\') {
            out += '\\';
            out += ch;
        } else if (c < 0x20) {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\u%04x", c);
            out += buf;
        } else {
            out += ch;
        }
    }
    return out + "\"";
}

// A finite double as JSON (JSON has no infinity or NaN: null).
std::string JsonNumber(double v) {
    if (!std::isfinite(v)) return "null";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.9g", v);
    return buf;
}

// ---------------------------------------------------------------------------------------
// The PLY export (engine/output.h, PlyBytes): its header's layout is checked, so that a
// server writing another layout is an error here rather than a garbled picture.

struct PatchPolygons {
    std::vector<float> positions;  // x, y, z of each patch's vertices, patch after patch
    std::vector<uint32_t> vertex_counts;  // per patch
};

[[noreturn]] void BadPly(const std::string& what) {
    throw RemoteError(
        grpc::Status(grpc::StatusCode::DATA_LOSS, "the solve's PLY export: " + what));
}

// The exposure the server's tone map used, from the header comment
// "comment vertex colours: patch radiosity B, exposure X, sRGB".
double PlyExposure(const std::string& header) {
    const std::string key = ", exposure ";
    const size_t at = header.find(key);
    if (at == std::string::npos) BadPly("no exposure in its header");
    return std::strtod(header.c_str() + at + key.size(), nullptr);
}

PatchPolygons ParsePly(const std::string& bytes) {
    const std::string end = "end_header\n";
    const size_t header_end = bytes.find(end);
    if (header_end == std::string::npos) BadPly("no end_header");
    std::istringstream header(bytes.substr(0, header_end));
    uint64_t vertices = 0, faces = 0;
    bool wide_lists = false;
    std::vector<std::string> vertex_props, face_props;
    std::vector<std::string>* props = nullptr;
    for (std::string line; std::getline(header, line);) {
        std::istringstream words(line);
        std::string word;
        words >> word;
        if (word == "element") {
            std::string name;
            uint64_t n = 0;
            words >> name >> n;
            if (name == "vertex") vertices = n, props = &vertex_props;
            if (name == "face") faces = n, props = &face_props;
        } else if (word == "property" && props) {
            props->push_back(line);
            if (line.find("property list uint") == 0) wide_lists = true;
        }
    }
    const std::vector<std::string> expected_vertex = {
        "property float x",   "property float y",     "property float z",
        "property uchar red", "property uchar green", "property uchar blue",
        "property float B_r", "property float B_g",   "property float B_b"};
    if (vertex_props != expected_vertex || face_props.size() != 4) {
        BadPly("an unexpected layout");
    }
    const size_t vertex_bytes = 3 * 4 + 3 + 3 * 4;
    const char* p = bytes.data() + header_end + end.size();
    const char* const stop = bytes.data() + bytes.size();
    if (uint64_t(stop - p) < vertices * vertex_bytes) BadPly("cut short in its vertices");
    std::vector<float> xyz(vertices * 3);
    for (uint64_t v = 0; v < vertices; ++v, p += vertex_bytes) {
        std::memcpy(&xyz[v * 3], p, 3 * sizeof(float));
    }
    PatchPolygons out;
    out.vertex_counts.reserve(faces);
    for (uint64_t f = 0; f < faces; ++f) {
        uint32_t n = 0;
        const size_t count_bytes = wide_lists ? 4 : 1;
        if (size_t(stop - p) < count_bytes) BadPly("cut short in its faces");
        if (wide_lists) {
            std::memcpy(&n, p, 4);
        } else {
            n = static_cast<unsigned char>(*p);
        }
        p += count_bytes;
        if (size_t(stop - p) < size_t(n) * 4 + 12) BadPly("cut short in its faces");
        for (uint32_t k = 0; k < n; ++k, p += 4) {
            uint32_t index;
            std::memcpy(&index, p, 4);
            if (index >= vertices) BadPly("a vertex index out of range");
            out.positions.insert(out.positions.end(), &xyz[index * 3],
                                 &xyz[index * 3] + 3);
        }
        p += 12;  // the face's B, which the stream sends fresher
        out.vertex_counts.push_back(n);
    }
    return out;
}

// `mesh_version` only for an adaptive solve (whose mesh changes); the plain scene's JSON
// stays as it was.
std::string SceneJson(const PatchPolygons& g, int64_t mesh_version = -1) {
    std::string s = "{";
    if (mesh_version >= 0) s += "\"mesh_version\":" + std::to_string(mesh_version) + ",";
    s += "\"patches\":" + std::to_string(g.vertex_counts.size()) + ",\"vertex_counts\":[";
    for (size_t i = 0; i < g.vertex_counts.size(); ++i) {
        if (i) s += ',';
        s += std::to_string(g.vertex_counts[i]);
    }
    s += "],\"positions\":[";
    for (size_t i = 0; i < g.positions.size(); ++i) {
        if (i) s += ',';
        s += JsonNumber(g.positions[i]);
    }
    return s + "]}";
}

// The polygons of an adaptive solve's leaves, in the order of `leaf_ids` (the order of the
// snapshot's leaf values, so that colour k is polygon k's).
PatchPolygons LeafPolygons(const std::vector<pb::Element>& elements,
                           const std::vector<uint32_t>& leaf_ids) {
    PatchPolygons out;
    out.vertex_counts.reserve(leaf_ids.size());
    for (const uint32_t id : leaf_ids) {
        if (id >= elements.size() || elements[id].id() != id) {
            throw RemoteError(grpc::Status(
                grpc::StatusCode::DATA_LOSS,
                "the stream names leaf " + std::to_string(id) + " before its element"));
        }
        const auto& polygon = elements[id].polygon();
        if (polygon.size() % 3 != 0 || polygon.size() < 9) {
            throw RemoteError(grpc::Status(
                grpc::StatusCode::DATA_LOSS,
                "leaf " + std::to_string(id) + " has no polygon of 3 or more vertices"));
        }
        for (const double v : polygon) out.positions.push_back(float(v));
        out.vertex_counts.push_back(uint32_t(polygon.size() / 3));
    }
    return out;
}

// The first chunk of the solve's PLY export, the rest cancelled: its header is all the
// exposure needs.
std::string PlyHead(RemoteClient& client, const std::string& id) {
    grpc::ClientContext context;
    pb::ExportResultRequest request;
    request.set_solve_id(id);
    request.set_format(pb::EXPORT_FORMAT_PLY);
    auto reader = client.stub().ExportResult(&context, request);
    pb::ExportChunk chunk;
    const bool got = reader->Read(&chunk);
    context.TryCancel();
    grpc::Status status = reader->Finish();
    if (!got) throw RemoteError(status);
    return chunk.data();
}

// ---------------------------------------------------------------------------------------
// The bridge's state: the newest snapshot as the page gets it.

class ViewState {
  public:
    // An adaptive solve's scene, set before the first snapshot that names its version.
    void SetScene(std::string json) {
        std::lock_guard<std::mutex> lock(mutex_);
        scene_ = std::move(json);
    }
    std::string Scene() const {
        std::lock_guard<std::mutex> lock(mutex_);
        return scene_;
    }
    void SetSnapshot(std::string json) {
        std::lock_guard<std::mutex> lock(mutex_);
        json_ = std::move(json);
    }
    void SetError(const std::string& error) {
        std::lock_guard<std::mutex> lock(mutex_);
        error_ = error;
    }
    // {"snapshot": ..., ..., "error": "..."}: the newest snapshot with the bridge's own
    // error, if its watch has failed.
    std::string Json() const {
        std::lock_guard<std::mutex> lock(mutex_);
        std::string s =
            json_.empty() ? "{\"snapshot\":null" : json_.substr(0, json_.size() - 1);
        return s + ",\"error\":" + JsonString(error_) + "}";
    }

  private:
    mutable std::mutex mutex_;
    std::string json_, error_, scene_;
};

std::string SnapshotJson(const RemoteSnapshot& s, double exposure, uint64_t max_paths,
                         size_t patch_count) {
    const pb::Progress& p = s.head.progress();
    std::string j = "{\"snapshot\":" + std::to_string(s.head.snapshot());
    j += ",\"state\":" + JsonString(StateName(s.head.state()));
    j += ",\"stop_reason\":" + JsonString(s.head.stop_reason());
    j += ",\"paths\":" + std::to_string(p.paths());
    j += ",\"max_paths\":" + std::to_string(max_paths);
    j += ",\"rays\":" + std::to_string(p.rays());
    j += ",\"elapsed_seconds\":" + JsonNumber(p.elapsed_seconds());
    j += ",\"relative_standard_error\":" + JsonNumber(p.relative_standard_error());
    j += ",\"variance_unreliable\":" +
         std::string(p.variance_unreliable() ? "true" : "false");
    j += ",\"policy\":" + JsonString(p.policy());
    j += ",\"policy_epoch\":" + std::to_string(p.policy_epoch());
    j += ",\"exposure\":" + JsonNumber(exposure);
    j += ",\"progress\":" + JsonString(ProgressText(p, max_paths));
    // Colours per patch, sRGB 8-bit, in patch order; a snapshot without per-patch values
    // (a late joiner's first) sends none and the page keeps what it shows.
    if (s.has_patches && s.patches.size() == patch_count) {
        std::vector<unsigned char> rgb(patch_count * 3);
        for (size_t k = 0; k < s.patches.size(); ++k) {
            for (int c = 0; c < 3; ++c) {
                rgb[size_t(s.patches[k]) * 3 + c] =
                    rad::ToSrgb8(float(s.radiosity[k * 3 + c] * exposure));
            }
        }
        j += ",\"colors\":[";
        for (size_t i = 0; i < rgb.size(); ++i) {
            if (i) j += ',';
            j += std::to_string(rgb[i]);
        }
        j += ']';
    }
    return j + "}";
}

// An adaptive solve's snapshot: as SnapshotJson, with the mesh version whose polygons the
// colours are for, the leaves drawn and the server's own count of leaves at that snapshot;
// colours per leaf in the order of that scene.
std::string AdaptiveSnapshotJson(const RemoteSnapshot& s, double exposure, uint64_t max_paths,
                                 int64_t mesh_version, size_t leaves_drawn) {
    // No patch count matches: the per-patch colours are never sent here.
    std::string j =
        SnapshotJson(s, exposure, max_paths, std::numeric_limits<size_t>::max());
    j.pop_back();
    j += ",\"mesh_version\":" + std::to_string(mesh_version);
    j += ",\"leaves\":" + std::to_string(leaves_drawn);
    j += ",\"server_leaves\":" + std::to_string(s.head.progress().leaves());
    if (s.has_leaf_values && s.leaf_ids.size() == leaves_drawn) {
        j += ",\"colors\":[";
        for (size_t k = 0; k < s.leaf_ids.size(); ++k) {
            for (int c = 0; c < 3; ++c) {
                if (k || c) j += ',';
                j += std::to_string(
                    rad::ToSrgb8(float(s.leaf_radiosity[k * 3 + c] * exposure)));
            }
        }
        j += ']';
    }
    return j + "}";
}

// ---------------------------------------------------------------------------------------
// The files of the page, read at start so that a missing one stops the command at once.

std::string DefaultWebRoot() {
    std::error_code ec;
    const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
    return ec ? std::string("view") : (exe.parent_path() / "view").string();
}

std::string ReadPageFile(const std::string& root, const std::string& name) {
    const std::string path = root + "/" + name;
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        ThrowInvalid("the page's file " + path +
                     " is missing (build with web/view's node_modules: `npm ci` in "
                     "web/view, then rebuild; or give --web-root)");
    }
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

std::pair<std::string, int> SplitListen(const std::string& listen) {
    const size_t colon = listen.rfind(':');
    if (colon == std::string::npos || colon == 0) {
        ThrowInvalid("--listen " + listen + ": expected HOST:PORT");
    }
    const std::string port = listen.substr(colon + 1);
    char* end = nullptr;
    const long n = std::strtol(port.c_str(), &end, 10);
    if (port.empty() || *end != '\0' || n < 0 || n > 65535) {
        ThrowInvalid("--listen " + listen + ": the port must be 0..65535");
    }
    return {listen.substr(0, colon), int(n)};
}

// An error as the page's controls show it: HTTP 400 for a refused request (bad policy,
// illegal state change), 502 when the server could not be reached or failed.
void SendError(httplib::Response& res, const std::exception& e) {
    res.status = ExitStatusFor(e) == 2 ? 400 : 502;
    res.set_content("{\"error\":" + JsonString(e.what()) + "}", "application/json");
}

}  // namespace

CLI::App* AddViewCommand(CLI::App& app, ViewArgs* a) {
    CLI::App* cmd = app.add_subcommand(
        "view", "Serve a live view of a solve in the browser (with its controls)");
    cmd->add_option("--server", a->server, "radiosity-server address, HOST:PORT")
        ->envname("RADIOSITY_SERVER")
        ->required();
    AddSecurityOptions(cmd, &a->tls_ca, &a->token_file);
    cmd->add_option("SOLVE", a->solve_id, "solve id")->required();
    cmd->add_option("--listen", a->listen,
                    "HOST:PORT the page is served on; port 0 picks a free one")
        ->capture_default_str();
    cmd->add_option("--web-root", a->web_root,
                    "directory of the page's files (default: view/ beside the binary)");
    return cmd;
}

int RunView(const ViewArgs& a) {
    const auto [host, port] = SplitListen(a.listen);
    const std::string root = a.web_root.empty() ? DefaultWebRoot() : a.web_root;
    // name -> (bytes, type)
    std::map<std::string, std::pair<std::string, std::string>> files;
    const std::pair<const char*, const char*> page[] = {
        {"index.html", "text/html; charset=utf-8"},
        {"view.js", "text/javascript"},
        {"three/three.module.js", "text/javascript"},
        {"three/three.core.js", "text/javascript"},
        {"three/OrbitControls.js", "text/javascript"},
    };
    for (const auto& f : page)
        files["/" + std::string(f.first)] = {ReadPageFile(root, f.first), f.second};

    // SIGINT and SIGTERM are taken by sigwait below, in every thread (gRPC's and
    // httplib's too, which inherit this mask).
    sigset_t signals;
    sigemptyset(&signals);
    sigaddset(&signals, SIGINT);
    sigaddset(&signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &signals, nullptr);

    RemoteClient client(a.server, SecurityFromFlags(a.tls_ca, a.token_file));
    const pb::SolveStatus status = client.GetSolve(a.solve_id);
    const bool adaptive = status.options().adaptive().enabled();
    const uint64_t max_paths = status.stopping().max_paths();
    ViewState state;
    size_t patch_count = 0;
    if (adaptive) {
        // No leaves yet: the first snapshot with leaf values brings them.
        state.SetScene(SceneJson({}, 0));
    } else {
        const PatchPolygons polygons =
            ParsePly(client.Export(a.solve_id, pb::EXPORT_FORMAT_PLY));
        state.SetScene(SceneJson(polygons));
        patch_count = polygons.vertex_counts.size();
    }

    // The watch's context outlives the watcher, so that stopping can cancel the call at
    // any moment once it has started.
    grpc::ClientContext watch_context;
    std::mutex watch_mutex;
    bool watch_started = false, stopping = false;
    const auto stop_watch = [&] {
        std::lock_guard<std::mutex> lock(watch_mutex);
        stopping = true;
        if (watch_started) watch_context.TryCancel();
    };
    std::thread watcher([&] {
        try {
            pb::WatchSolveRequest request;
            request.set_solve_id(a.solve_id);
            std::unique_ptr<grpc::ClientReader<pb::SolveUpdate>> reader;
            {
                std::lock_guard<std::mutex> lock(watch_mutex);
                if (stopping) return;
                reader = client.stub().WatchSolve(&watch_context, request);
                watch_started = true;
            }
            SnapshotAssembler assembler;
            pb::SolveUpdate update;
            double exposure = 1;
            Clock::time_point exposed_at;
            bool exposed = false;
            // Adaptive: the leaves the scene has now, and its version.
            std::vector<uint32_t> scene_leaves;
            int64_t mesh_version = 0;
            while (reader->Read(&update)) {
                if (!assembler.Add(update)) continue;
                const RemoteSnapshot& s = assembler.snapshot();
                const bool final = s.head.state() == pb::SOLVE_STATE_DONE ||
                                   s.head.state() == pb::SOLVE_STATE_CANCELLED ||
                                   s.head.state() == pb::SOLVE_STATE_FAILED;
                const bool has_values = adaptive ? s.has_leaf_values : s.has_patches;
                if (has_values &&
                    (!exposed || final ||
                     Clock::now() - exposed_at > std::chrono::milliseconds(500))) {
                    exposure = PlyExposure(PlyHead(client, a.solve_id));
                    exposed_at = Clock::now();
                    exposed = true;
                }
                if (!adaptive) {
                    state.SetSnapshot(SnapshotJson(s, exposure, max_paths, patch_count));
                    continue;
                }
                if (s.has_leaf_values && s.elements && s.leaf_ids != scene_leaves) {
                    // The scene first, so that a page that sees the new version in /state
                    // gets its polygons (or newer ones, with a version of their own).
                    state.SetScene(SceneJson(LeafPolygons(*s.elements, s.leaf_ids),
                                             ++mesh_version));
                    scene_leaves = s.leaf_ids;
                }
                state.SetSnapshot(AdaptiveSnapshotJson(s, exposure, max_paths, mesh_version,
                                                       scene_leaves.size()));
            }
            const grpc::Status finished = reader->Finish();
            std::lock_guard<std::mutex> lock(watch_mutex);
            if (!finished.ok() && !stopping) {
                state.SetError("watching " + a.solve_id + ": " +
                               finished.error_message());
            }
        } catch (const std::exception& e) {
            state.SetError("watching " + a.solve_id + ": " + e.what());
        }
    });

    httplib::Server http;
    for (const auto& f : files) {
        const std::string name = f.first;
        http.Get(name == "/index.html" ? "/" : name,
                 [&files, name](const httplib::Request&, httplib::Response& res) {
                     const auto& file = files.at(name);
                     res.set_content(file.first, file.second.c_str());
                 });
    }
    // Browsers ask for one; there is none, and no error in the page's console either.
    http.Get("/favicon.ico",
             [](const httplib::Request&, httplib::Response& res) { res.status = 204; });
    http.Get("/scene", [&](const httplib::Request&, httplib::Response& res) {
        // An adaptive solve's changes with its mesh.
        if (adaptive) res.set_header("Cache-Control", "no-store");
        res.set_content(state.Scene(), "application/json");
    });
    http.Get("/state", [&](const httplib::Request&, httplib::Response& res) {
        res.set_header("Cache-Control", "no-store");
        res.set_content(state.Json(), "application/json");
    });
    // The controls. Each answers the solve's status after the change.
    const auto update = [&](pb::UpdateSolveRequest request, httplib::Response& res) {
        request.set_solve_id(a.solve_id);
        const pb::SolveStatus st = client.UpdateSolve(request);
        res.set_content(
            "{\"state\":" + JsonString(StateName(st.state())) +
                ",\"policy\":" + JsonString(st.progress().policy()) +
                ",\"policy_epoch\":" + std::to_string(st.progress().policy_epoch()) + "}",
            "application/json");
    };
    http.Post("/policy", [&](const httplib::Request& req, httplib::Response& res) {
        try {
            // A page may name no file for the bridge to read.
            if (req.body.rfind("file:", 0) == 0) {
                ThrowInvalid(
                    "file: policies are not taken from the page; use "
                    "`radiosity refine --policy file:PATH`");
            }
            pb::UpdateSolveRequest request;
            ToProto(PolicyFromFlag(req.body), /*clamp=*/true, request.mutable_policy());
            update(std::move(request), res);
        } catch (const std::exception& e) {
            SendError(res, e);
        }
    });
    const auto action = [&](pb::UpdateSolveRequest::Action act) {
        return [&, act](const httplib::Request&, httplib::Response& res) {
            try {
                pb::UpdateSolveRequest request;
                request.set_action(act);
                update(std::move(request), res);
            } catch (const std::exception& e) {
                SendError(res, e);
            }
        };
    };
    // The controls answer only requests that carry the page's header: a browser sends a
    // custom header cross-origin only after a CORS preflight, which the bridge does not
    // grant, so another site open in the same browser cannot pause or steer the solve.
    http.set_pre_routing_handler([](const httplib::Request& req, httplib::Response& res) {
        if (req.method == "POST" && req.get_header_value("X-Radiosity-View") != "1") {
            res.status = 403;
            res.set_content(
                "{\"error\":\"controls take the page's X-Radiosity-View "
                "header\"}",
                "application/json");
            return httplib::Server::HandlerResponse::Handled;
        }
        return httplib::Server::HandlerResponse::Unhandled;
    });
    http.Post("/pause", action(pb::UpdateSolveRequest::ACTION_PAUSE));
    http.Post("/resume", action(pb::UpdateSolveRequest::ACTION_RESUME));

    const int bound = port == 0 ? http.bind_to_any_port(host)
                                : (http.bind_to_port(host, port) ? port : -1);
    if (bound < 0) {
        stop_watch();
        watcher.join();
        ThrowInvalid("--listen " + a.listen + ": cannot listen there (in use?)");
    }
    std::printf("radiosity: view of %s at http://%s:%d/\n", a.solve_id.c_str(),
                host.c_str(), bound);
    std::fflush(stdout);
    std::thread server([&] { http.listen_after_bind(); });

    int signal_number = 0;
    sigwait(&signals, &signal_number);
    http.stop();
    server.join();
    stop_watch();
    watcher.join();
    return 0;
}

}  // namespace rad::cli
