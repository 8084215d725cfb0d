#include "engine/region.h"

#include <algorithm>
#include <charconv>
#include <cstddef>

#include "engine/error.h"

namespace rad {
namespace {

std::vector<std::string_view> Split(std::string_view s, char sep) {
    std::vector<std::string_view> out;
    while (true) {
        size_t k = s.find(sep);
        out.push_back(s.substr(0, k));
        if (k == std::string_view::npos) return out;
        s = s.substr(k + 1);
    }
}

uint64_t Number(std::string_view s, const std::string& what) {
    uint64_t v = 0;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc() || p != s.data() + s.size()) {
        ThrowInvalid("region '" + what + "': '" + std::string(s) + "' is not an index");
    }
    return v;
}

// Parses "0-9,15" into a mark per index below `limit`. Marks, not a list of indices, so
// that the work and memory stay O(limit + text) however often the ranges repeat: a short
// spec of many whole ranges would otherwise list every index once per range.
std::vector<char> Indices(std::string_view list, uint64_t limit, const std::string& what,
                          const char* noun, const char* nouns) {
    std::vector<char> out(limit, 0);
    for (std::string_view item : Split(list, ',')) {
        size_t dash = item.find('-');
        uint64_t a = Number(item.substr(0, dash), what);
        uint64_t b =
            dash == std::string_view::npos ? a : Number(item.substr(dash + 1), what);
        if (b < a || b >= limit) {
            ThrowInvalid("region '" + what + "': " + noun + " " + std::string(item) +
                         " is out of range (the scene has " + std::to_string(limit) +
                         " " + nouns + ")");
        }
        if (b - a > 100'000'000) ThrowInvalid("region '" + what + "': range too large");
        std::fill(out.begin() + ptrdiff_t(a), out.begin() + ptrdiff_t(b) + 1, char(1));
    }
    return out;
}

}  // namespace

double Region::Area(const Scene& scene) const {
    double a = 0;
    for (uint32_t i : patches) a += scene.area(i);
    return a;
}

Region ParseRegion(const Scene& scene, std::string_view text) {
    Region r;
    r.text = std::string(text);
    size_t colon = text.find(':');
    std::string_view kind = text.substr(0, colon);
    std::string_view arg = colon == std::string_view::npos ? "" : text.substr(colon + 1);
    if (arg.empty()) {
        ThrowInvalid("region '" + r.text +
                     "': expected patches:LIST, faces:LIST or material:NAME[+NAME]");
    }
    if (kind == "patches") {
        const std::vector<char> marked =
            Indices(arg, scene.num_patches(), r.text, "patch", "patches");
        for (size_t i = 0; i < marked.size(); ++i) {
            if (marked[i]) r.patches.push_back(uint32_t(i));
        }
    } else if (kind == "faces") {
        const std::vector<char> face =
            Indices(arg, scene.num_faces(), r.text, "face", "faces");
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            if (face[scene.patch(i).face]) r.patches.push_back(uint32_t(i));
        }
    } else if (kind == "material") {
        std::vector<char> mat(scene.materials().size(), 0);
        for (std::string_view name : Split(arg, '+')) {
            bool found = false;
            for (size_t m = 0; m < scene.materials().size(); ++m) {
                if (scene.materials()[m].name == name) mat[m] = 1, found = true;
            }
            if (!found) {
                std::string known;
                for (const auto& m : scene.materials())
                    known += (known.empty() ? "" : ", ") + m.name;
                ThrowInvalid("region '" + r.text + "': no material named '" +
                             std::string(name) + "' (the scene has: " + known + ")");
            }
        }
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            if (mat[scene.patch(i).material]) r.patches.push_back(uint32_t(i));
        }
    } else {
        ThrowInvalid("region '" + r.text +
                     "': expected patches:LIST, faces:LIST or material:NAME[+NAME]");
    }
    std::sort(r.patches.begin(), r.patches.end());
    r.patches.erase(std::unique(r.patches.begin(), r.patches.end()), r.patches.end());
    if (r.patches.empty()) ThrowInvalid("region '" + r.text + "' holds no patch");
    return r;
}

}  // namespace rad
