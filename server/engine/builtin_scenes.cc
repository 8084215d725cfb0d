#include "engine/builtin_scenes.h"

#include <array>
#include <charconv>
#include <cmath>
#include <map>
#include <tuple>
#include <vector>

#include "engine/error.h"

namespace rad {
namespace {

using Quad = std::vector<Vec3>;

// Parses "key=value,key=value" into numbers, rejecting unknown keys.
std::map<std::string, double> ParseParams(std::string_view name, std::string_view params,
                                          const std::vector<std::string>& allowed) {
    std::map<std::string, double> out;
    while (!params.empty()) {
        size_t comma = params.find(',');
        std::string_view item = params.substr(0, comma);
        params = comma == std::string_view::npos ? "" : params.substr(comma + 1);
        size_t eq = item.find('=');
        std::string key(item.substr(0, eq));
        bool known = false;
        for (const auto& a : allowed) known |= a == key;
        if (eq == std::string_view::npos || !known) {
            std::string list;
            for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
            ThrowInvalid("builtin:" + std::string(name) + ": bad parameter '" +
                         std::string(item) + "' (expected key=value with key one of: " +
                         (list.empty() ? "none" : list) + ")");
        }
        std::string_view value = item.substr(eq + 1);
        double v = 0;
        auto [ptr, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
        if (ec != std::errc() || ptr != value.data() + value.size() ||
            !std::isfinite(v)) {
            ThrowInvalid("builtin:" + std::string(name) + ": parameter " + key +
                         " is not a number: '" + std::string(value) + "'");
        }
        out[key] = v;
    }
    return out;
}

void AddQuads(SceneBuilder& b, const std::vector<Quad>& quads, uint32_t material,
              const std::string& where) {
    for (const Quad& q : quads) b.AddFace(q, material, where);
}

// Adds convex face q as the triangles of its fan from q[0], each split into k^2 similar
// triangles in q's orientation: 2 k^2 triangles for a quad, on the very surfaces that the
// face's own patch casts rays against (a face that is slightly warped, as the Cornell
// box's red wall is, stays on its fan's two planes). A point is the sum of its
// triangle's corners weighted by integer ratios, computed in double, so that a point on
// an edge depends on that edge's two corners alone and comes out bit for bit the same
// for both faces (or fan triangles) that share the edge: the split scene is as watertight
// as the unsplit one.
void AddSplitFace(SceneBuilder& b, const Quad& q, int k, uint32_t material,
                  const std::string& where) {
    for (size_t f = 1; f + 1 < q.size(); ++f) {
        const std::array<Vec3, 3> corner{q[0], q[f], q[f + 1]};
        auto at = [&](int i, int j) {
            const std::array<double, 3> w{double(k - i - j) / k, double(i) / k,
                                          double(j) / k};
            double p[3] = {0, 0, 0};
            for (int c = 0; c < 3; ++c) {
                for (int v = 0; v < 3; ++v) p[c] += double(corner[v][c]) * w[v];
            }
            return Vec3(float(p[0]), float(p[1]), float(p[2]));
        };
        for (int j = 0; j < k; ++j) {
            for (int i = 0; i + j < k; ++i) {
                b.AddFace(std::vector<Vec3>{at(i, j), at(i + 1, j), at(i, j + 1)},
                          material, where);
                if (i + j + 1 < k) {
                    b.AddFace(
                        std::vector<Vec3>{at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)},
                        material, where);
                }
            }
        }
    }
}

Scene Cornell(std::string_view params, const BuildOptions& options) {
    // light=S scales the light's side by S about its centre at the same power (E / S^2):
    // a small light is where gathering fails.
    // split=K models every face as 2 K^2 triangles (over-tessellated input: the same
    // surfaces as many more faces).
    auto params_map = ParseParams("cornell", params, {"light", "split"});
    const float light_scale =
        float(params_map.count("light") ? params_map["light"] : 1.0);
    if (!(light_scale > 0 && light_scale <= 1)) {
        ThrowInvalid("builtin:cornell: light must be in (0, 1]");
    }
    const double split_param = params_map.count("split") ? params_map["split"] : 0;
    if (params_map.count("split") && !(split_param >= 1 && split_param <= 256 &&
                                       split_param == std::floor(split_param))) {
        ThrowInvalid("builtin:cornell: split must be a whole number in [1, 256]");
    }
    const int split = int(split_param);
    // Published Cornell box data (graphics.cornell.edu), converted from mm to m. Every
    // face is listed counter-clockwise as seen from the inside of the box.
    auto v = [](float x, float y, float z) {
        return Vec3(x * 1e-3f, y * 1e-3f, z * 1e-3f);
    };
    SceneBuilder b("builtin:cornell");
    const std::string w = "builtin:cornell";
    auto add_quads = [&](const std::vector<Quad>& quads, uint32_t material) {
        for (const Quad& q : quads) {
            if (split > 0) {
                AddSplitFace(b, q, split, material, w);
            } else {
                b.AddFace(q, material, w);
            }
        }
    };
    // Reflectances: the usual RGB reductions of the measured spectra. The light's E is
    // chosen so that the lit walls come out near B ~ 1 W/m^2 per channel.
    uint32_t white = b.AddMaterial({"white", Rgb(0.725f, 0.71f, 0.68f), Rgb(0)}, w);
    uint32_t red = b.AddMaterial({"red", Rgb(0.63f, 0.065f, 0.05f), Rgb(0)}, w);
    uint32_t green = b.AddMaterial({"green", Rgb(0.14f, 0.45f, 0.091f), Rgb(0)}, w);
    const float s2 = light_scale * light_scale;
    uint32_t light =
        b.AddMaterial({"light", Rgb(0.78f), Rgb(17.0f / s2, 12.0f / s2, 4.0f / s2)}, w);
    // Light square [213, 343] x [227, 332] (mm), scaled about its centre.
    const float lx0 = 278 - 65 * light_scale, lx1 = 278 + 65 * light_scale;
    const float lz0 = 279.5f - 52.5f * light_scale, lz1 = 279.5f + 52.5f * light_scale;

    add_quads(
        {// floor
         {v(552.8f, 0, 0), v(0, 0, 0), v(0, 0, 559.2f), v(549.6f, 0, 559.2f)},
         // ceiling, with the light's square cut out as four quads around it
         {v(556, 548.8f, 0), v(556, 548.8f, 559.2f), v(lx1, 548.8f, lz1),
          v(lx1, 548.8f, lz0)},
         {v(556, 548.8f, 559.2f), v(0, 548.8f, 559.2f), v(lx0, 548.8f, lz1),
          v(lx1, 548.8f, lz1)},
         {v(0, 548.8f, 559.2f), v(0, 548.8f, 0), v(lx0, 548.8f, lz0),
          v(lx0, 548.8f, lz1)},
         {v(0, 548.8f, 0), v(556, 548.8f, 0), v(lx1, 548.8f, lz0), v(lx0, 548.8f, lz0)},
         // back wall
         {v(549.6f, 0, 559.2f), v(0, 0, 559.2f), v(0, 548.8f, 559.2f),
          v(556, 548.8f, 559.2f)}},
        white);
    // right wall (x = 0, green) and left wall (x ~ 550, red), as seen by the camera
    add_quads({{v(0, 0, 559.2f), v(0, 0, 0), v(0, 548.8f, 0), v(0, 548.8f, 559.2f)}},
              green);
    add_quads({{v(552.8f, 0, 0), v(549.6f, 0, 559.2f), v(556, 548.8f, 559.2f),
                v(556, 548.8f, 0)}},
              red);
    add_quads(
        {// short block: top and four sides
         {v(130, 165, 65), v(82, 165, 225), v(240, 165, 272), v(290, 165, 114)},
         {v(290, 0, 114), v(290, 165, 114), v(240, 165, 272), v(240, 0, 272)},
         {v(130, 0, 65), v(130, 165, 65), v(290, 165, 114), v(290, 0, 114)},
         {v(82, 0, 225), v(82, 165, 225), v(130, 165, 65), v(130, 0, 65)},
         {v(240, 0, 272), v(240, 165, 272), v(82, 165, 225), v(82, 0, 225)},
         // tall block: top and four sides
         {v(423, 330, 247), v(265, 330, 296), v(314, 330, 456), v(472, 330, 406)},
         {v(423, 0, 247), v(423, 330, 247), v(472, 330, 406), v(472, 0, 406)},
         {v(472, 0, 406), v(472, 330, 406), v(314, 330, 456), v(314, 0, 456)},
         {v(314, 0, 456), v(314, 330, 456), v(265, 330, 296), v(265, 0, 296)},
         {v(265, 0, 296), v(265, 330, 296), v(423, 330, 247), v(423, 0, 247)}},
        white);
    // The light fills the hole in the ceiling, facing down; shared edges keep it
    // watertight.
    add_quads({{v(lx1, 548.8f, lz0), v(lx1, 548.8f, lz1), v(lx0, 548.8f, lz1),
                v(lx0, 548.8f, lz0)}},
              light);
    // Published camera: 35 mm focal length, 25 mm film, at (278, 273, -800) looking +z.
    b.SetCamera({v(278, 273, -800), v(278, 273, 0), Vec3(0, 1, 0),
                 float(2 * std::atan(12.5 / 35.0) * 180 / M_PI)});
    return std::move(b).Build(options);
}

// Faces of the box [0,w]x[0,h]x[0,d] facing inwards, in the documented order.
std::vector<Quad> BoxQuads(float w, float h, float d, bool open) {
    std::vector<Quad> q = {
        {{0, 0, 0}, {0, 0, d}, {w, 0, d}, {w, 0, 0}},  // floor, normal +y
        {{0, h, 0}, {w, h, 0}, {w, h, d}, {0, h, d}},  // ceiling, normal -y
        {{0, 0, 0}, {w, 0, 0}, {w, h, 0}, {0, h, 0}},  // back z=0, normal +z
        {{0, 0, d}, {0, h, d}, {w, h, d}, {w, 0, d}},  // front z=d, normal -z
        {{0, 0, 0}, {0, h, 0}, {0, h, d}, {0, 0, d}},  // left x=0, normal +x
        {{w, 0, 0}, {w, 0, d}, {w, h, d}, {w, h, 0}},  // right x=w, normal -x
    };
    if (open) q.erase(q.begin() + 3);
    return q;
}

Scene Furnace(std::string_view params, const BuildOptions& options) {
    auto p = ParseParams("furnace", params, {"r"});
    const float r = float(p.count("r") ? p["r"] : 0.5);
    SceneBuilder b("builtin:furnace");
    uint32_t m = b.AddMaterial({"furnace", Rgb(r), Rgb(1.0f)}, "builtin:furnace");
    AddQuads(b, BoxQuads(1, 1, 1, false), m, "builtin:furnace");
    b.SetCamera({{0.5f, 0.5f, 2.2f}, {0.5f, 0.5f, 0.5f}, {0, 1, 0}, 40});
    return std::move(b).Build(options);
}

Scene Box(std::string_view params, const BuildOptions& options) {
    auto p = ParseParams("box", params, {"w", "h", "d", "open"});
    auto get = [&](const char* k, double def) { return p.count(k) ? p[k] : def; };
    float w = float(get("w", 1)), h = float(get("h", 1)), d = float(get("d", 1));
    if (!(w > 0 && h > 0 && d > 0))
        ThrowInvalid("builtin:box: sizes w, h, d must be > 0");
    bool open = get("open", 0) != 0;
    SceneBuilder b("builtin:box");
    const std::string where = "builtin:box";
    // One material per face, so that every patch differs and the exact solution is a
    // non-trivial 6x6 system per channel.
    std::vector<Material> mats = {
        {"floor", Rgb(0.7f, 0.5f, 0.3f), Rgb(0)},
        {"ceiling", Rgb(0.2f, 0.25f, 0.3f), Rgb(1.0f, 0.8f, 0.6f)},
        {"back", Rgb(0.6f, 0.6f, 0.6f), Rgb(0)},
        {"front", Rgb(0.4f, 0.45f, 0.5f), Rgb(0)},
        {"left", Rgb(0.6f, 0.1f, 0.1f), Rgb(0)},
        {"right", Rgb(0.1f, 0.6f, 0.1f), Rgb(0)},
    };
    if (open) mats.erase(mats.begin() + 3);
    auto quads = BoxQuads(w, h, d, open);
    for (size_t i = 0; i < quads.size(); ++i) {
        b.AddFace(quads[i], b.AddMaterial(mats[i], where), where);
    }
    float size = std::max(w, std::max(h, d));
    b.SetCamera({{w / 2, h / 2, open ? d + 2.2f * size : d * 0.999f},
                 {w / 2, h / 2, 0},
                 {0, 1, 0},
                 open ? 40.0f : 90.0f});
    return std::move(b).Build(options);
}

// Two 2 x 2 x 2 rooms side by side, a (x in [0,2]) and b (x in [2,4]), joined by a square
// window of side `window` in the middle of the shared wall, a small light under each
// ceiling. Room a is the "wasted" region when the far wall of b is the region of
// interest.
Scene Rooms(std::string_view params, const BuildOptions& options) {
    auto p = ParseParams("rooms", params, {"window", "ra", "rb"});
    auto get = [&](const char* k, double def) { return p.count(k) ? p[k] : def; };
    const float window = float(get("window", 0.4));
    if (!(window > 0 && window < 2))
        ThrowInvalid("builtin:rooms: window must be in (0, 2)");
    const std::string where = "builtin:rooms";
    SceneBuilder b(where);
    uint32_t room_a =
        b.AddMaterial({"room_a", Rgb(float(get("ra", 0.9))), Rgb(0)}, where);
    uint32_t room_b =
        b.AddMaterial({"room_b", Rgb(float(get("rb", 0.6))), Rgb(0)}, where);
    uint32_t far_wall =
        b.AddMaterial({"far_wall", Rgb(float(get("rb", 0.6))), Rgb(0)}, where);
    uint32_t light = b.AddMaterial({"light", Rgb(0), Rgb(10)}, where);
    for (auto [x0, x1, m] :
         {std::tuple{0.0f, 2.0f, room_a}, std::tuple{2.0f, 4.0f, room_b}}) {
        AddQuads(b,
                 {{{x0, 0, 0}, {x0, 0, 2}, {x1, 0, 2}, {x1, 0, 0}},   // floor
                  {{x0, 2, 0}, {x1, 2, 0}, {x1, 2, 2}, {x0, 2, 2}},   // ceiling
                  {{x0, 0, 0}, {x1, 0, 0}, {x1, 2, 0}, {x0, 2, 0}},   // z = 0
                  {{x0, 0, 2}, {x0, 2, 2}, {x1, 2, 2}, {x1, 0, 2}}},  // z = 2
                 m, where);
    }
    AddQuads(b, {{{0, 0, 0}, {0, 2, 0}, {0, 2, 2}, {0, 0, 2}}}, room_a, where);
    AddQuads(b, {{{4, 0, 0}, {4, 0, 2}, {4, 2, 2}, {4, 2, 0}}}, far_wall, where);
    // The shared wall x = 2 around the window, once facing each room.
    const float h0 = 1 - window / 2, h1 = 1 + window / 2;
    for (auto [y0, y1, z0, z1] : {std::array<float, 4>{0, h0, 0, 2},
                                  {h1, 2, 0, 2},
                                  {h0, h1, 0, h0},
                                  {h0, h1, h1, 2}}) {
        AddQuads(b, {{{2, y0, z0}, {2, y0, z1}, {2, y1, z1}, {2, y1, z0}}}, room_a,
                 where);
        AddQuads(b, {{{2, y0, z0}, {2, y1, z0}, {2, y1, z1}, {2, y0, z1}}}, room_b,
                 where);
    }
    for (float cx : {1.0f, 3.0f}) {
        AddQuads(b,
                 {{{cx - 0.2f, 1.99f, 0.8f},
                   {cx + 0.2f, 1.99f, 0.8f},
                   {cx + 0.2f, 1.99f, 1.2f},
                   {cx - 0.2f, 1.99f, 1.2f}}},
                 light, where);
    }
    b.SetCamera({{2, 1, 7.5f}, {2, 1, 1}, {0, 1, 0}, 40});
    return std::move(b).Build(options);
}

}  // namespace

bool IsBuiltinSpec(std::string_view spec) { return spec.starts_with("builtin:"); }

Scene MakeBuiltinScene(std::string_view spec, const BuildOptions& options) {
    std::string_view rest = spec.substr(std::string_view("builtin:").size());
    size_t colon = rest.find(':');
    std::string_view name = rest.substr(0, colon);
    std::string_view params =
        colon == std::string_view::npos ? "" : rest.substr(colon + 1);
    if (name == "cornell") return Cornell(params, options);
    if (name == "furnace") return Furnace(params, options);
    if (name == "box") return Box(params, options);
    if (name == "rooms") return Rooms(params, options);
    throw Error(ErrorCode::kNotFound,
                "unknown built-in scene '" + std::string(spec) +
                    "' (known: builtin:cornell[:light=..,split=..], builtin:furnace, "
                    "builtin:box[:w=..,h=..,d=..,open=1], "
                    "builtin:rooms[:window=..,ra=..,rb=..])");
}

}  // namespace rad
