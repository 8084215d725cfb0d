#include "engine/gltf_loader.h"

// The implementation lives in Debian's libtinygltf (linked, not compiled here), which
// brings its own JSON parser and decodes images through the system's libstb.
#include <stb_image.h>
#include <tiny_gltf.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>
#include <vector>

#include "engine/error.h"
#include "engine/file_util.h"

namespace rad {
namespace {

// Column-major 4x4, as glTF stores node matrices: m[col * 4 + row].
struct Mat4 {
    std::array<double, 16> m{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
};

Mat4 operator*(const Mat4& a, const Mat4& b) {
    Mat4 r;
    for (int c = 0; c < 4; ++c) {
        for (int row = 0; row < 4; ++row) {
            double s = 0;
            for (int k = 0; k < 4; ++k) s += a.m[k * 4 + row] * b.m[c * 4 + k];
            r.m[c * 4 + row] = s;
        }
    }
    return r;
}

// The node's local transform: its matrix, or T * R * S (glTF 2.0, 5.25 "node").
Mat4 LocalTransform(const tinygltf::Node& node) {
    Mat4 out;
    if (node.matrix.size() == 16) {
        std::copy(node.matrix.begin(), node.matrix.end(), out.m.begin());
        return out;
    }
    double t[3] = {0, 0, 0}, s[3] = {1, 1, 1}, q[4] = {0, 0, 0, 1};
    if (node.translation.size() == 3) std::copy_n(node.translation.begin(), 3, t);
    if (node.scale.size() == 3) std::copy_n(node.scale.begin(), 3, s);
    if (node.rotation.size() == 4) std::copy_n(node.rotation.begin(), 4, q);
    const double x = q[0], y = q[1], z = q[2], w = q[3];
    const double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w),
                         2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w),
                         2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)};
    for (int c = 0; c < 3; ++c) {
        for (int row = 0; row < 3; ++row) out.m[c * 4 + row] = r[c * 3 + row] * s[c];
    }
    for (int row = 0; row < 3; ++row) out.m[12 + row] = t[row];
    return out;
}

Vec3 TransformPoint(const Mat4& a, const double p[3]) {
    double o[3];
    for (int row = 0; row < 3; ++row) {
        o[row] = a.m[row] * p[0] + a.m[4 + row] * p[1] + a.m[8 + row] * p[2] + a.m[12 + row];
    }
    return {float(o[0]), float(o[1]), float(o[2])};
}

// A transform that mirrors (negative determinant of its linear part) turns the front
// side round: glTF then takes clockwise triangles as front facing (3.7.2.1).
bool Mirrors(const Mat4& a) {
    const auto& m = a.m;
    const double det = m[0] * (m[5] * m[10] - m[9] * m[6]) - m[4] * (m[1] * m[10] - m[9] * m[2]) +
                       m[8] * (m[1] * m[6] - m[5] * m[2]);
    return det < 0;
}

std::string Named(const char* kind, int index, const std::string& name) {
    std::string s = std::string(kind) + " " + std::to_string(index);
    if (!name.empty()) s += " '" + name + "'";
    return s;
}

std::string Format(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
}

// One accessor's elements, checked to lie inside their buffer.
struct AccessorView {
    const unsigned char* data = nullptr;
    size_t stride = 0, count = 0;
    int component_type = 0, components = 0;
    bool normalized = false;

    // Component c of element i as a number; normalized integers mapped to [0, 1] or
    // [-1, 1] (3.11).
    double Get(size_t i, int c) const {
        const unsigned char* p =
            data + i * stride + size_t(c) * tinygltf::GetComponentSizeInBytes(component_type);
        switch (component_type) {
            case TINYGLTF_COMPONENT_TYPE_FLOAT: {
                float v;
                std::memcpy(&v, p, 4);
                return v;
            }
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
                return normalized ? *p / 255.0 : *p;
            case TINYGLTF_COMPONENT_TYPE_BYTE: {
                const double v = double(int8_t(*p));
                return normalized ? std::max(v / 127.0, -1.0) : v;
            }
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
                uint16_t v;
                std::memcpy(&v, p, 2);
                return normalized ? v / 65535.0 : v;
            }
            case TINYGLTF_COMPONENT_TYPE_SHORT: {
                int16_t v;
                std::memcpy(&v, p, 2);
                return normalized ? std::max(v / 32767.0, -1.0) : double(v);
            }
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
                uint32_t v;
                std::memcpy(&v, p, 4);
                return v;
            }
            default:
                return 0;
        }
    }
};

// A base colour texture as the averaging reads it.
struct TextureRef {
    const tinygltf::Image* image = nullptr;
    int wrap_s = TINYGLTF_TEXTURE_WRAP_REPEAT, wrap_t = TINYGLTF_TEXTURE_WRAP_REPEAT;
    int tex_coord = 0;
};

double SrgbToLinear(double v) {
    return v <= 0.04045 ? v / 12.92 : std::pow((v + 0.055) / 1.055, 2.4);
}

// SrgbToLinear of each 8-bit value, decoded once: averaging a large texture reads each
// texel's three channels, and a pow per channel was most of a load's time.
const std::array<double, 256>& Srgb8ToLinear() {
    static const std::array<double, 256> table = [] {
        std::array<double, 256> t;
        for (int v = 0; v < 256; ++v) t[size_t(v)] = SrgbToLinear(v / 255.0);
        return t;
    }();
    return table;
}

// Texel index of integer-valued coordinate k on an axis of n texels under a wrap mode.
double Wrap(double k, double n, int mode) {
    if (mode == TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE) return std::clamp(k, 0.0, n - 1);
    if (mode == TINYGLTF_TEXTURE_WRAP_MIRRORED_REPEAT) {
        double r = std::fmod(k, 2 * n);
        if (r < 0) r += 2 * n;
        return r < n ? r : 2 * n - 1 - r;
    }
    double r = std::fmod(k, n);
    return r < 0 ? r + n : r;
}

// Linear RGB of texel (x, y) (integer-valued, wrapped here); base colour textures are
// sRGB encoded (glTF 2.0, 3.9.2).
RgbD Texel(const TextureRef& t, double x, double y) {
    const tinygltf::Image& im = *t.image;
    const size_t i = size_t(Wrap(x, im.width, t.wrap_s));
    const size_t j = size_t(Wrap(y, im.height, t.wrap_t));
    const size_t bytes = size_t(im.bits / 8);
    const size_t at = (j * size_t(im.width) + i) * size_t(im.component) * bytes;
    RgbD out;
    for (int c = 0; c < 3; ++c) {
        const size_t k = im.component >= 3 ? size_t(c) : 0;  // grey: one channel for all
        if (bytes == 2) {
            uint16_t s;
            std::memcpy(&s, &im.image[at + k * 2], 2);
            out[c] = SrgbToLinear(s / 65535.0);
        } else {
            out[c] = Srgb8ToLinear()[im.image[at + k]];
        }
    }
    return out;
}

// The mean linear colour of the texels a triangle covers: those whose centres lie in the
// triangle in texel space (texel (i, j) has its centre at uv ((i + 0.5) / W,
// (j + 0.5) / H)), wrapped by the sampler's modes. A triangle that covers no texel centre
// takes the texel under its uv centroid. Past kExactTexels texels in the triangle's
// bounding box (a large triangle, or one repeating the texture many times), kSamples
// points of the box's R2 sequence (Roberts' Kronecker sequence of the plastic number)
// stand in for the texels, so the cost per triangle stays bounded. A regular grid would
// not do: its spacing can be a whole multiple of a repeating texture's period and read
// one column of it only.
constexpr double kExactTexels = 1 << 16;
constexpr int kSamples = 1 << 16;
// Texture coordinates past this are refused.
constexpr double kMaxUv = 1 << 24;

RgbD MeanTexel(const TextureRef& t, const double uv[3][2]) {
    const double w = t.image->width, h = t.image->height;
    double p[3][2];
    for (int k = 0; k < 3; ++k) p[k][0] = uv[k][0] * w - 0.5, p[k][1] = uv[k][1] * h - 0.5;
    const double x0 = std::ceil(std::min({p[0][0], p[1][0], p[2][0]}));
    const double x1 = std::floor(std::max({p[0][0], p[1][0], p[2][0]}));
    const double y0 = std::ceil(std::min({p[0][1], p[1][1], p[2][1]}));
    const double y1 = std::floor(std::max({p[0][1], p[1][1], p[2][1]}));
    const double area2 = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) -
                         (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
    auto inside = [&](double x, double y) {
        double e[3];
        for (int k = 0; k < 3; ++k) {
            const double* a = p[k];
            const double* b = p[(k + 1) % 3];
            e[k] = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
        }
        return area2 > 0 ? (e[0] >= 0 && e[1] >= 0 && e[2] >= 0)
                         : (e[0] <= 0 && e[1] <= 0 && e[2] <= 0);
    };
    RgbD sum;
    double n = 0;
    if (area2 != 0 && x1 >= x0 && y1 >= y0) {
        const double nx = x1 - x0 + 1, ny = y1 - y0 + 1;
        if (nx * ny <= kExactTexels) {
            for (double y = y0; y <= y1; ++y) {
                for (double x = x0; x <= x1; ++x) {
                    if (inside(x, y)) sum += Texel(t, x, y), ++n;
                }
            }
        } else {
            // 1/g and 1/g^2 for the plastic number g (g^3 = g + 1).
            constexpr double kA1 = 0.7548776662466927, kA2 = 0.5698402909980532;
            double u = 0.5, v = 0.5;
            for (int k = 0; k < kSamples; ++k) {
                const double x = x0 - 0.5 + u * nx, y = y0 - 0.5 + v * ny;
                if (inside(x, y)) sum += Texel(t, std::round(x), std::round(y)), ++n;
                u += kA1, v += kA2;
                u -= u >= 1 ? 1 : 0, v -= v >= 1 ? 1 : 0;
            }
        }
    }
    if (n > 0) return sum * (1 / n);
    const double cx = (p[0][0] + p[1][0] + p[2][0]) / 3, cy = (p[0][1] + p[1][1] + p[2][1]) / 3;
    return Texel(t, std::round(cx), std::round(cy));
}

// The extensions this loader reads; a file that requires any other is refused.
bool Understood(const std::string& extension) {
    return extension == "KHR_materials_emissive_strength";
}

// Serves a glTF's external uris to tinygltf from the caller's reader (tinygltf's file
// system callbacks), remembering what was asked for and not found.
struct FileServer {
    const GltfFileReader* read = nullptr;
    std::map<std::string, std::optional<std::string>> cache;
    std::vector<std::string> missing;

    const std::optional<std::string>& Get(const std::string& uri) {
        auto it = cache.find(uri);
        if (it == cache.end()) it = cache.emplace(uri, (*read)(uri)).first;
        return it->second;
    }
    static bool Exists(const std::string& uri, void* self) {
        auto* s = static_cast<FileServer*>(self);
        if (s->Get(uri)) return true;
        s->missing.push_back(uri);
        return false;
    }
    static std::string Expand(const std::string& uri, void*) { return uri; }
    static bool Read(std::vector<unsigned char>* out, std::string* err,
                     const std::string& uri, void* self) {
        const auto& bytes = static_cast<FileServer*>(self)->Get(uri);
        if (!bytes) {
            if (err) *err += "file '" + uri + "' not found\n";
            return false;
        }
        out->assign(bytes->begin(), bytes->end());
        return true;
    }
    static bool Write(std::string* err, const std::string&, const std::vector<unsigned char>&,
                      void*) {
        if (err) *err += "writing is not supported\n";
        return false;
    }
};

// tinygltf's image loader, behind BuildOptions::max_image_pixels. An image's header
// declares its size, and a PNG of one colour compresses about a thousandfold, so a few
// MiB of file could otherwise ask for gigabytes: the size is read first, and an image
// that takes the file past the limit is refused before it is decoded.
//
// It also checks what tinygltf does not: that an image's buffer view lies inside its
// buffer. tinygltf hands over the view's bytes as they are declared, and a view past the
// buffer had stb's PNG decoder read beyond it (a heap overflow the gltf fuzzer found).
struct ImageBudget {
    uint64_t limit = 0, used = 0;  // pixels
    const tinygltf::Model* model = nullptr;  // being parsed: its buffers come first
};
bool LoadBoundedImage(tinygltf::Image* image, const int index, std::string* err,
                      std::string* warn, int req_width, int req_height,
                      const unsigned char* bytes, int size, void* self) {
    ImageBudget& budget = *static_cast<ImageBudget*>(self);
    if (image->bufferView >= 0) {
        // tinygltf has checked both indices before it calls here.
        const tinygltf::BufferView& view = budget.model->bufferViews[size_t(image->bufferView)];
        const size_t held = budget.model->buffers[size_t(view.buffer)].data.size();
        if (view.byteLength != size_t(size)) {  // tinygltf cast it to int
            if (err) {
                *err += "image " + std::to_string(index) + ": bufferView " +
                        std::to_string(image->bufferView) + " is 2 GiB or larger\n";
            }
            return false;
        }
        if (view.byteOffset > held || view.byteLength > held - view.byteOffset) {
            if (err) {
                *err += "image " + std::to_string(index) + ": bufferView " +
                        std::to_string(image->bufferView) + " (bytes " +
                        std::to_string(view.byteOffset) + " to " +
                        std::to_string(view.byteOffset + view.byteLength) +
                        ") runs past its buffer (" + std::to_string(held) + " bytes)\n";
            }
            return false;
        }
    }
    int width = 0, height = 0, channels = 0;
    if (stbi_info_from_memory(bytes, size, &width, &height, &channels)) {
        budget.used += uint64_t(width) * uint64_t(height);
        if (budget.used > budget.limit) {
            if (err) {
                *err += "image " + std::to_string(index) + " (" + std::to_string(width) +
                        " x " + std::to_string(height) + " pixels) takes the file's images " +
                        "past the " + std::to_string(budget.limit) + " pixels they may " +
                        "have in all\n";
            }
            return false;
        }
    }
    // An image stb cannot read is tinygltf's to refuse, with its own message.
    return tinygltf::LoadImageData(image, index, err, warn, req_width, req_height, bytes,
                                   size, nullptr);
}

std::string Trimmed(std::string s) {
    while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.pop_back();
    for (char& c : s) {
        if (c == '\n') c = ';';
    }
    return s;
}

// Walks the scene's node tree and turns every triangle into a face of `builder`.
class GltfReader {
  public:
    GltfReader(const std::string& file, const tinygltf::Model& model, SceneBuilder* builder)
        : file_(file), model_(model), builder_(*builder) {}

    void Read() {
        for (const std::string& e : model_.extensionsRequired) {
            if (!Understood(e)) {
                ThrowInvalid(file_ + ": the file requires extension " + e +
                             ", which this loader does not support");
            }
        }
        for (const std::string& e : model_.extensionsUsed) {
            if (!Understood(e)) Ignore("extension " + e, "");
        }
        if (!model_.cameras.empty()) Ignore("cameras (pictures use the default view)", "");
        if (!model_.animations.empty()) Ignore("animations (the scene is read at rest)", "");
        if (!model_.lights.empty()) Ignore("KHR_lights_punctual lights (only emissive "
                                           "surfaces emit)", "");

        std::vector<int> roots;
        if (!model_.scenes.empty()) {
            const int s = model_.defaultScene >= 0 ? model_.defaultScene : 0;
            if (size_t(s) >= model_.scenes.size()) {
                ThrowInvalid(file_ + ": scene " + std::to_string(s) + " does not exist");
            }
            roots = model_.scenes[size_t(s)].nodes;
        } else {
            // No scene: every node that is no other's child is a root.
            std::vector<char> child(model_.nodes.size(), 0);
            for (const auto& n : model_.nodes) {
                for (int c : n.children) {
                    if (c >= 0 && size_t(c) < child.size()) child[size_t(c)] = 1;
                }
            }
            for (size_t i = 0; i < child.size(); ++i) {
                if (!child[i]) roots.push_back(int(i));
            }
        }
        std::vector<char> on_path(model_.nodes.size(), 0);
        reached_.assign(model_.nodes.size(), 0);
        for (int r : roots) Visit(r, Mat4{}, &on_path);
        if (faces_ == 0) ThrowInvalid(file_ + ": the scene has no triangles");
    }

    // The notes on what was ignored, one line per kind.
    std::vector<std::string> Notes() const {
        std::vector<std::string> out;
        for (const auto& [what, where] : ignored_) {
            std::string line = file_ + ": " + what + " ignored";
            if (!where.empty()) {
                line += " (";
                size_t k = 0;
                for (const std::string& w : where) {
                    if (k == 3) {
                        line += ", and " + std::to_string(where.size() - 3) + " more";
                        break;
                    }
                    line += (k++ ? ", " : "") + w;
                }
                line += ")";
            }
            out.push_back(line);
        }
        if (skipped_primitives_ > 0) {
            out.push_back(file_ + ": " + std::to_string(skipped_primitives_) +
                          " primitive(s) not of mode TRIANGLES (points, lines, strips, "
                          "fans) ignored");
        }
        return out;
    }

  private:
    void Ignore(const std::string& what, const std::string& where) {
        auto& names = ignored_[what];
        if (!where.empty()) names.insert(where);
    }

    void Visit(int index, const Mat4& parent, std::vector<char>* on_path) {
        if (index < 0 || size_t(index) >= model_.nodes.size()) {
            ThrowInvalid(file_ + ": node " + std::to_string(index) + " does not exist");
        }
        if ((*on_path)[size_t(index)]) {
            ThrowInvalid(file_ + ": node " + std::to_string(index) +
                         " is its own ancestor (the node hierarchy has a cycle)");
        }
        // glTF 2.0 makes the node hierarchy disjoint trees: a node has one parent at
        // most. A node reached again would be read again with its whole subtree, and a
        // chain of nodes each listing the next twice is 2^depth reads from a short file.
        if (reached_[size_t(index)]) {
            ThrowInvalid(file_ + ": node " + std::to_string(index) +
                         " is reached twice (a child of two nodes, or listed twice); a "
                         "node may have one parent at most");
        }
        reached_[size_t(index)] = 1;
        const tinygltf::Node& node = model_.nodes[size_t(index)];
        const Mat4 world = parent * LocalTransform(node);
        if (node.skin >= 0) Ignore("skins (meshes are read in their bind pose)", "");
        if (node.mesh >= 0) AddMesh(index, node, world);
        (*on_path)[size_t(index)] = 1;
        for (int c : node.children) Visit(c, world, on_path);
        (*on_path)[size_t(index)] = 0;
    }

    AccessorView View(int index, const std::string& where, const char* what) const {
        if (index < 0 || size_t(index) >= model_.accessors.size()) {
            ThrowInvalid(where + ": " + what + " accessor " + std::to_string(index) +
                         " does not exist");
        }
        const tinygltf::Accessor& a = model_.accessors[size_t(index)];
        const std::string at = where + ": " + what + " (accessor " + std::to_string(index) + ")";
        if (a.sparse.isSparse) ThrowInvalid(at + " is sparse, which is not supported");
        if (a.bufferView < 0 || size_t(a.bufferView) >= model_.bufferViews.size()) {
            ThrowInvalid(at + " has no buffer view");
        }
        const tinygltf::BufferView& bv = model_.bufferViews[size_t(a.bufferView)];
        if (bv.buffer < 0 || size_t(bv.buffer) >= model_.buffers.size()) {
            ThrowInvalid(at + ": its buffer view refers to buffer " +
                         std::to_string(bv.buffer) + ", which does not exist");
        }
        const std::vector<unsigned char>& data = model_.buffers[size_t(bv.buffer)].data;
        if (bv.byteOffset > data.size() || bv.byteLength > data.size() - bv.byteOffset) {
            ThrowInvalid(at + ": its buffer view (bytes " + std::to_string(bv.byteOffset) +
                         " + " + std::to_string(bv.byteLength) + ") runs past the end of " +
                         "its buffer (" + std::to_string(data.size()) + " bytes)");
        }
        const int csize = tinygltf::GetComponentSizeInBytes(uint32_t(a.componentType));
        const int ncomp = tinygltf::GetNumComponentsInType(uint32_t(a.type));
        if (csize <= 0 || ncomp <= 0) ThrowInvalid(at + " has an unknown type");
        const size_t element = size_t(csize) * size_t(ncomp);
        const size_t stride = bv.byteStride ? bv.byteStride : element;
        if (stride < element) {
            ThrowInvalid(at + ": byteStride " + std::to_string(stride) +
                         " is smaller than an element (" + std::to_string(element) +
                         " bytes)");
        }
        if (a.count > 0 &&
            (a.byteOffset > bv.byteLength ||
             (a.count - 1) > (bv.byteLength - a.byteOffset) / stride ||
             (a.count - 1) * stride + element > bv.byteLength - a.byteOffset)) {
            ThrowInvalid(at + ": " + std::to_string(a.count) +
                         " elements run past the end of its buffer view");
        }
        AccessorView v;
        v.data = data.data() + bv.byteOffset + a.byteOffset;
        v.stride = stride;
        v.count = a.count;
        v.component_type = a.componentType;
        v.components = ncomp;
        v.normalized = a.normalized;
        return v;
    }

    // The builder's material for a glTF material with reflectance `r` (baseColorFactor,
    // times a texture mean where one is given); one per distinct value.
    uint32_t MaterialFor(int index, const Rgb& r, const Rgb& e, const std::string& where) {
        const tinygltf::Material& m = model_.materials[size_t(index)];
        const std::string name = Named("material", index, m.name);
        for (int c = 0; c < 3; ++c) {
            if (!(r[c] >= 0 && r[c] < 1)) {
                ThrowInvalid(where + ": " + name + " has reflectance (baseColorFactor" +
                             (m.pbrMetallicRoughness.baseColorTexture.index >= 0
                                  ? " x the mean of baseColorTexture"
                                  : "") +
                             ") " + Format(r[c]) + " in channel " + "RGB"[c] +
                             "; it must be in [0, 1) (R >= 1 has no radiosity solution)");
            }
        }
        const auto key = std::make_tuple(index, r[0], r[1], r[2]);
        if (auto it = materials_.find(key); it != materials_.end()) return it->second;
        const uint32_t id = builder_.AddMaterial(
            {m.name.empty() ? "material " + std::to_string(index) : m.name, r, e}, where);
        materials_.emplace(key, id);
        return id;
    }

    // E of a material: emissiveFactor x KHR_materials_emissive_strength, in W/m^2.
    Rgb Emission(int index, const std::string& where) {
        const tinygltf::Material& m = model_.materials[size_t(index)];
        const std::string name = Named("material", index, m.name);
        double strength = 1;
        if (auto it = m.extensions.find("KHR_materials_emissive_strength");
            it != m.extensions.end() && it->second.Has("emissiveStrength")) {
            const tinygltf::Value& v = it->second.Get("emissiveStrength");
            if (!v.IsNumber()) {
                ThrowInvalid(where + ": " + name + ": emissiveStrength is not a number");
            }
            strength = v.GetNumberAsDouble();
        }
        Rgb e;
        for (int c = 0; c < 3; ++c) {
            const double f = m.emissiveFactor.size() == 3 ? m.emissiveFactor[size_t(c)] : 0;
            const double v = f * strength;
            if (!std::isfinite(v) || v < 0 || !std::isfinite(float(v))) {
                ThrowInvalid(where + ": " + name + " has emission (emissiveFactor x " +
                             "emissiveStrength) " + Format(v) + " in channel " + "RGB"[c] +
                             "; it must be finite and >= 0");
            }
            e[c] = float(v);
        }
        return e;
    }

    // Notes what a material has that the solution does not use.
    void NoteMaterial(int index) {
        if (!noted_.insert(index).second) return;
        const tinygltf::Material& m = model_.materials[size_t(index)];
        const std::string name = "'" + (m.name.empty() ? std::to_string(index) : m.name) + "'";
        const auto& pbr = m.pbrMetallicRoughness;
        if (pbr.metallicRoughnessTexture.index >= 0) Ignore("metallicRoughnessTexture", name);
        if (m.normalTexture.index >= 0) Ignore("normalTexture", name);
        if (m.occlusionTexture.index >= 0) Ignore("occlusionTexture", name);
        if (m.emissiveTexture.index >= 0) {
            Ignore("emissiveTexture (emission is emissiveFactor alone)", name);
        }
        if (m.alphaMode != "OPAQUE") Ignore("alphaMode " + m.alphaMode + " (surfaces are opaque)", name);
        if (m.doubleSided) {
            Ignore("doubleSided (patches are one-sided: each triangle emits and reflects on "
                   "its counter-clockwise front side only)",
                   name);
        }
        for (const auto& [ext, value] : m.extensions) {
            if (!Understood(ext)) Ignore("material extension " + ext, name);
        }
        if (pbr.baseColorTexture.extensions.count("KHR_texture_transform")) {
            Ignore("KHR_texture_transform (the texture is averaged untransformed)", name);
        }
    }

    TextureRef BaseTexture(int material, const std::string& where) const {
        const tinygltf::Material& m = model_.materials[size_t(material)];
        const tinygltf::TextureInfo& info = m.pbrMetallicRoughness.baseColorTexture;
        const std::string name = Named("material", material, m.name);
        if (size_t(info.index) >= model_.textures.size()) {
            ThrowInvalid(where + ": " + name + ": baseColorTexture " +
                         std::to_string(info.index) + " does not exist");
        }
        const tinygltf::Texture& tex = model_.textures[size_t(info.index)];
        if (tex.source < 0 || size_t(tex.source) >= model_.images.size()) {
            ThrowInvalid(where + ": " + name + ": texture " + std::to_string(info.index) +
                         " has no image");
        }
        TextureRef t;
        t.image = &model_.images[size_t(tex.source)];
        t.tex_coord = info.texCoord;
        const tinygltf::Image& im = *t.image;
        if (im.width <= 0 || im.height <= 0 || (im.bits != 8 && im.bits != 16) ||
            im.component < 1 ||
            im.image.size() < size_t(im.width) * size_t(im.height) * size_t(im.component) *
                                  size_t(im.bits / 8)) {
            ThrowInvalid(where + ": " + name + ": image " + std::to_string(tex.source) +
                         " of its baseColorTexture could not be decoded");
        }
        if (tex.sampler >= 0 && size_t(tex.sampler) < model_.samplers.size()) {
            t.wrap_s = model_.samplers[size_t(tex.sampler)].wrapS;
            t.wrap_t = model_.samplers[size_t(tex.sampler)].wrapT;
        }
        return t;
    }

    void AddMesh(int node_index, const tinygltf::Node& node, const Mat4& world) {
        if (size_t(node.mesh) >= model_.meshes.size()) {
            ThrowInvalid(file_ + ": " + Named("node", node_index, node.name) + " refers to mesh " +
                         std::to_string(node.mesh) + ", which does not exist");
        }
        const tinygltf::Mesh& mesh = model_.meshes[size_t(node.mesh)];
        const bool mirrored = Mirrors(world);
        for (size_t p = 0; p < mesh.primitives.size(); ++p) {
            const tinygltf::Primitive& prim = mesh.primitives[p];
            const std::string where = file_ + ": " + Named("node", node_index, node.name) + ", " +
                                      Named("mesh", node.mesh, mesh.name) + ", primitive " +
                                      std::to_string(p);
            if (prim.mode != TINYGLTF_MODE_TRIANGLES) {
                ++skipped_primitives_;
                continue;
            }
            if (!prim.targets.empty()) Ignore("morph targets (the base mesh is used)", "");
            AddPrimitive(prim, world, mirrored, where);
        }
    }

    void AddPrimitive(const tinygltf::Primitive& prim, const Mat4& world, bool mirrored,
                      const std::string& where) {
        auto pos = prim.attributes.find("POSITION");
        if (pos == prim.attributes.end()) ThrowInvalid(where + " has no POSITION attribute");
        const AccessorView positions = View(pos->second, where, "POSITION");
        if (positions.component_type != TINYGLTF_COMPONENT_TYPE_FLOAT ||
            positions.components != 3) {
            ThrowInvalid(where + ": POSITION must be float VEC3");
        }
        if (prim.material < 0 || size_t(prim.material) >= model_.materials.size()) {
            ThrowInvalid(where + (prim.material < 0
                                      ? " has no material; glTF's default material has "
                                        "base colour 1, and a reflectance must be below 1"
                                      : ": material " + std::to_string(prim.material) +
                                            " does not exist"));
        }
        NoteMaterial(prim.material);
        const Rgb emission = Emission(prim.material, where);
        const auto& pbr = model_.materials[size_t(prim.material)].pbrMetallicRoughness;
        Rgb factor(1, 1, 1);
        if (pbr.baseColorFactor.size() >= 3) {
            factor = Rgb(float(pbr.baseColorFactor[0]), float(pbr.baseColorFactor[1]),
                         float(pbr.baseColorFactor[2]));
        }
        std::optional<TextureRef> texture;
        AccessorView uvs;
        if (pbr.baseColorTexture.index >= 0) {
            texture = BaseTexture(prim.material, where);
            const std::string set = "TEXCOORD_" + std::to_string(texture->tex_coord);
            auto uv = prim.attributes.find(set);
            if (uv == prim.attributes.end()) {
                ThrowInvalid(where + ": its material's baseColorTexture uses " + set +
                             ", which the primitive does not have");
            }
            uvs = View(uv->second, where, set.c_str());
            if (uvs.components != 2 || uvs.count != positions.count ||
                (uvs.component_type != TINYGLTF_COMPONENT_TYPE_FLOAT && !uvs.normalized)) {
                ThrowInvalid(where + ": " + set + " must be VEC2 (float or normalized), one " +
                             "per POSITION");
            }
        }
        const uint32_t plain = texture ? 0 : MaterialFor(prim.material, factor, emission, where);

        size_t count = positions.count;
        AccessorView indices;
        if (prim.indices >= 0) {
            indices = View(prim.indices, where, "indices");
            if (indices.components != 1 ||
                (indices.component_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
                 indices.component_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
                 indices.component_type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)) {
                ThrowInvalid(where + ": indices must be unsigned byte, short or int scalars");
            }
            count = indices.count;
        }
        if (count % 3 != 0) {
            ThrowInvalid(where + ": " + std::to_string(count) + (prim.indices >= 0 ? " indices" : " vertices") +
                         " do not make whole triangles (a multiple of 3)");
        }
        for (size_t t = 0; t < count / 3; ++t) {
            const std::string at = where + ", triangle " + std::to_string(t);
            size_t v[3];
            for (int k = 0; k < 3; ++k) {
                const size_t i = 3 * t + size_t(k);
                v[k] = prim.indices >= 0 ? size_t(indices.Get(i, 0)) : i;
                if (v[k] >= positions.count) {
                    ThrowInvalid(at + ": index " + std::to_string(v[k]) + " is out of range (" +
                                 "POSITION has " + std::to_string(positions.count) + " vertices)");
                }
            }
            if (mirrored) std::swap(v[1], v[2]);
            Vec3 polygon[3];
            for (int k = 0; k < 3; ++k) {
                const double p[3] = {positions.Get(v[k], 0), positions.Get(v[k], 1),
                                     positions.Get(v[k], 2)};
                polygon[k] = TransformPoint(world, p);
            }
            uint32_t material = plain;
            if (texture) {
                double uv[3][2];
                for (int k = 0; k < 3; ++k) {
                    uv[k][0] = uvs.Get(v[k], 0), uv[k][1] = uvs.Get(v[k], 1);
                    if (!std::isfinite(uv[k][0]) || !std::isfinite(uv[k][1])) {
                        ThrowInvalid(at + ": TEXCOORD_" + std::to_string(texture->tex_coord) +
                                     " is not finite");
                    }
                    // Far past any real use, and texel-space coordinates stay exact
                    // integers in a double (images are below 2^27 texels a side).
                    if (std::abs(uv[k][0]) > kMaxUv || std::abs(uv[k][1]) > kMaxUv) {
                        ThrowInvalid(at + ": TEXCOORD_" + std::to_string(texture->tex_coord) +
                                     " is beyond +-2^24 (a texture repeated more than " +
                                     "16,777,216 times)");
                    }
                }
                const RgbD mean = MeanTexel(*texture, uv);
                Rgb r;
                for (int c = 0; c < 3; ++c) r[c] = float(factor[c] * mean[c]);
                material = MaterialFor(prim.material, r, emission, at);
            }
            builder_.AddFace(polygon, material, at);
            ++faces_;
        }
    }

    const std::string& file_;
    const tinygltf::Model& model_;
    SceneBuilder& builder_;
    std::map<std::tuple<int, float, float, float>, uint32_t> materials_;
    std::set<int> noted_;
    std::vector<char> reached_;  // per node: visited already (Visit)
    std::map<std::string, std::set<std::string>> ignored_;
    size_t skipped_primitives_ = 0;
    size_t faces_ = 0;
};

}  // namespace

bool IsGltfName(std::string_view name) {
    auto ends = [&](std::string_view suffix) {
        if (name.size() < suffix.size()) return false;
        for (size_t i = 0; i < suffix.size(); ++i) {
            const char c = name[name.size() - suffix.size() + i];
            if (std::tolower(static_cast<unsigned char>(c)) != suffix[i]) return false;
        }
        return true;
    };
    return ends(".gltf") || ends(".glb");
}

Scene LoadGltfFromBytes(const std::string& name, const std::string& bytes,
                        const GltfFileReader& read_file, const BuildOptions& options) {
    if (bytes.size() > 0xffffffffu) ThrowInvalid(name + ": file larger than 4 GiB");
    tinygltf::TinyGLTF parser;
    FileServer files;
    files.read = &read_file;
    parser.SetFsCallbacks({&FileServer::Exists, &FileServer::Expand, &FileServer::Read,
                           &FileServer::Write, &files});
    tinygltf::Model model;
    ImageBudget images{options.max_image_pixels, 0, &model};
    parser.SetImageLoader(&LoadBoundedImage, &images);
    std::string err, warn;
    const bool binary = bytes.size() >= 4 && bytes.compare(0, 4, "glTF") == 0;
    bool ok = false;
    try {
        ok = binary ? parser.LoadBinaryFromMemory(
                          &model, &err, &warn,
                          reinterpret_cast<const unsigned char*>(bytes.data()),
                          unsigned(bytes.size()), "")
                    : parser.LoadASCIIFromString(&model, &err, &warn, bytes.data(),
                                                 unsigned(bytes.size()), "");
    } catch (const std::exception& e) {
        // The JSON library may throw on a value of the wrong type; it is the file's fault.
        ThrowInvalid(name + ": not a valid glTF file (" + e.what() + ")");
    }
    if (!files.missing.empty()) {
        throw Error(ErrorCode::kNotFound, name + ": file '" + files.missing.front() +
                                              "' (a buffer or image uri) not found");
    }
    if (images.used > images.limit) {
        throw Error(ErrorCode::kResourceExhausted, name + ": " + Trimmed(err));
    }
    if (!ok) {
        ThrowInvalid(name + ": " + (err.empty() ? std::string("not a valid glTF file")
                                                : Trimmed(err)));
    }

    SceneBuilder builder(name, options.max_patches);
    GltfReader reader(name, model, &builder);
    reader.Read();
    for (const std::string& note : reader.Notes()) builder.AddWarning(note);
    if (!warn.empty()) builder.AddWarning(name + ": glTF parser: " + Trimmed(warn));
    // Files are measured as finely as OBJ files (obj_loader.cc).
    BuildOptions checked = options;
    checked.warp_tolerance = std::min(options.warp_tolerance, 1e-3);
    return std::move(builder).Build(checked);
}

Scene LoadGltfFile(const std::string& path, const BuildOptions& options) {
    std::optional<std::string> bytes = ReadWholeFile(path);
    if (!bytes) throw Error(ErrorCode::kNotFound, path + ": cannot open scene file");
    const std::filesystem::path dir = std::filesystem::path(path).parent_path();
    return LoadGltfFromBytes(
        path, *bytes, [&](const std::string& uri) { return ReadWholeFile(dir / uri); }, options);
}

}  // namespace rad
