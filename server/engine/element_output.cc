#include "engine/element_output.h"

#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <map>
#include <sstream>
#include <tuple>

#include "engine/error.h"
#include "engine/write_util.h"

namespace rad {

namespace {

using write_util::AppendBytes;
using write_util::PutShortest;

// Per patch, the area-weighted mean of its leaves' B: what the pictures' tone map reads.
std::vector<PatchResult> PatchMeans(const ElementMesh& mesh,
                                    const std::vector<PatchResult>& results) {
    const Scene& scene = mesh.scene();
    std::vector<PatchResult> per_patch(scene.num_patches());
    std::vector<double> area(scene.num_patches(), 0);
    for (uint32_t e : mesh.Leaves()) {
        const Element& el = mesh.element(e);
        per_patch[el.patch].radiosity += results[e].radiosity * el.area;
        area[el.patch] += el.area;
    }
    for (size_t p = 0; p < per_patch.size(); ++p) {
        if (area[p] > 0) per_patch[p].radiosity = per_patch[p].radiosity / area[p];
    }
    return per_patch;
}

}  // namespace

void WriteElementCsv(std::ostream& out, const ElementMesh& mesh,
                     const std::vector<PatchResult>& results) {
    out << "element,parent,patch,level,area,B_r,B_g,B_b,var_r,var_g,var_b\n";
    for (uint32_t e : mesh.Leaves()) {
        const Element& el = mesh.element(e);
        out << e << ',';
        if (el.parent != Element::kNone) out << el.parent;
        out << ',' << el.patch << ',' << el.level << ',';
        PutShortest(out, el.area);
        for (int c = 0; c < 3; ++c) out << ',', PutShortest(out, results[e].radiosity[c]);
        for (int c = 0; c < 3; ++c) out << ',', PutShortest(out, results[e].variance[c]);
        out << '\n';
    }
}

float ElementExposure(const ElementMesh& mesh, const std::vector<PatchResult>& results) {
    return Exposure(mesh.scene(), PatchMeans(mesh, results));
}

void WriteElementCsvFile(const std::string& path, const ElementMesh& mesh,
                         const std::vector<PatchResult>& results) {
    std::ostringstream s;
    WriteElementCsv(s, mesh, results);
    WriteFileBytes(path, s.str());
}

std::string ElementPlyBytes(const ElementMesh& mesh, const std::vector<PatchResult>& results,
                            const std::string& comment) {
    static_assert(std::endian::native == std::endian::little,
                  "the PLY writer copies little-endian values as they are in memory");
    const Scene& scene = mesh.scene();
    const float exposure = Exposure(scene, PatchMeans(mesh, results));
    const SmoothField field = mesh.Smooth(results);
    const std::vector<ElementMesh::MeshFace> faces = mesh.LeafMesh(results, field);
    // Vertices shared by position and value, numbered in first use.
    using Key = std::tuple<float, float, float, float, float, float>;
    std::map<Key, uint32_t> index;
    std::vector<std::pair<Vec3, Rgb>> vertices;
    std::vector<std::vector<uint32_t>> lists;
    size_t widest = 0;
    for (const ElementMesh::MeshFace& f : faces) {
        std::vector<uint32_t> list;
        for (size_t k = 0; k < f.points.size(); ++k) {
            const Vec3& p = f.points[k];
            const Rgb v(f.values[k]);
            const Key key{p.x, p.y, p.z, v[0], v[1], v[2]};
            auto [it, added] = index.try_emplace(key, uint32_t(vertices.size()));
            if (added) vertices.push_back({p, v});
            list.push_back(it->second);
        }
        widest = std::max(widest, list.size());
        lists.push_back(std::move(list));
    }
    const bool short_lists = widest <= 255;
    std::ostringstream header;
    header << "ply\nformat binary_little_endian 1.0\n";
    if (!comment.empty()) header << "comment " << comment << "\n";
    header << "comment adaptive elements: " << faces.size() << " leaves; vertex colours: "
           << "interpolated radiosity B, exposure " << exposure << ", sRGB\n"
           << "element vertex " << vertices.size() << "\n"
           << "property float x\nproperty float y\nproperty float z\n"
           << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
           << "property float B_r\nproperty float B_g\nproperty float B_b\n"
           << "element face " << faces.size() << "\n"
           << "property list " << (short_lists ? "uchar" : "uint") << " uint vertex_indices\n"
           << "property float B_r\nproperty float B_g\nproperty float B_b\n"
           << "end_header\n";
    std::string out = std::move(header).str();
    for (const auto& [p, v] : vertices) {
        AppendBytes(&out, p.x), AppendBytes(&out, p.y), AppendBytes(&out, p.z);
        for (int c = 0; c < 3; ++c) AppendBytes(&out, ToSrgb8(v[c] * exposure));
        for (int c = 0; c < 3; ++c) AppendBytes(&out, v[c]);
    }
    for (size_t k = 0; k < faces.size(); ++k) {
        if (short_lists) {
            AppendBytes(&out, uint8_t(lists[k].size()));
        } else {
            AppendBytes(&out, uint32_t(lists[k].size()));
        }
        for (uint32_t i : lists[k]) AppendBytes(&out, i);
        for (int c = 0; c < 3; ++c) AppendBytes(&out, float(faces[k].radiosity[c]));
    }
    return out;
}

void WriteElementPlyFile(const std::string& path, const ElementMesh& mesh,
                         const std::vector<PatchResult>& results, const std::string& comment) {
    WriteFileBytes(path, ElementPlyBytes(mesh, results, comment));
}

std::string ElementPngBytes(const RayCaster& caster, const ElementMesh& mesh,
                            const std::vector<PatchResult>& results, bool flat,
                            const RenderOptions& options) {
    const Scene& scene = mesh.scene();
    const SmoothField field = mesh.Smooth(results);
    const Shader shade = [&](uint32_t patch, const Vec3& x) {
        if (flat) return results[mesh.Locate(patch, x).leaf].radiosity;
        return mesh.Evaluate(field, patch, x);
    };
    return PngBytes(
        RenderShaded(scene, caster, Exposure(scene, PatchMeans(mesh, results)), shade, options),
        options);
}

void WriteElementPng(const std::string& path, const RayCaster& caster,
                     const ElementMesh& mesh, const std::vector<PatchResult>& results,
                     bool flat, const RenderOptions& options) {
    WriteFileBytes(path, ElementPngBytes(caster, mesh, results, flat, options));
}

namespace {

// A cursor over the PLY's bytes.
class Reader {
  public:
    explicit Reader(std::string_view bytes) : bytes_(bytes) {}
    std::string_view Line() {
        const size_t end = bytes_.find('\n', at_);
        if (end == std::string_view::npos) ThrowInvalid("PLY: the header does not end");
        std::string_view line = bytes_.substr(at_, end - at_);
        at_ = end + 1;
        return line;
    }
    template <typename T>
    T Get() {
        if (bytes_.size() - at_ < sizeof(T)) ThrowInvalid("PLY: the data ends early");
        T v;
        std::memcpy(&v, bytes_.data() + at_, sizeof(T));
        at_ += sizeof(T);
        return v;
    }
    bool done() const { return at_ == bytes_.size(); }

  private:
    std::string_view bytes_;
    size_t at_ = 0;
};

struct Property {
    std::string type, name;
    std::string list_count, list_item;  // for a list property
};

double ReadScalar(Reader& r, const std::string& type) {
    if (type == "float") return r.Get<float>();
    if (type == "uchar") return r.Get<uint8_t>();
    if (type == "uint") return r.Get<uint32_t>();
    if (type == "int") return r.Get<int32_t>();
    ThrowInvalid("PLY: unsupported property type " + type);
}

}  // namespace

namespace {

// A list length or vertex index: any type, but a whole number in [0, 2^32). Checked
// before the conversion, which is undefined for -1 or 1e30 (found by fuzzing ReadPly).
size_t ReadIndex(Reader& r, const std::string& type, const char* what) {
    const double v = ReadScalar(r, type);
    if (!(v >= 0 && v < 4294967296.0 && v == std::floor(v))) {
        ThrowInvalid(std::string("PLY: a ") + what + " that is not a whole number in [0, 2^32)");
    }
    return size_t(v);
}

}  // namespace

PlyMesh ReadPly(std::string_view bytes) {
    Reader r(bytes);
    if (r.Line() != "ply") ThrowInvalid("PLY: not a PLY file (no 'ply' line)");
    if (r.Line() != "format binary_little_endian 1.0") {
        ThrowInvalid("PLY: only binary_little_endian 1.0 is read");
    }
    struct ElementSpec {
        std::string name;
        size_t count = 0;
        std::vector<Property> properties;
    };
    std::vector<ElementSpec> specs;
    for (;;) {
        std::istringstream line{std::string(r.Line())};
        std::string word;
        line >> word;
        if (word == "end_header") break;
        if (word == "comment" || word.empty()) continue;
        if (word == "element") {
            ElementSpec s;
            if (!(line >> s.name >> s.count)) ThrowInvalid("PLY: malformed element line");
            if (s.count > bytes.size()) ThrowInvalid("PLY: element count past the file's size");
            specs.push_back(s);
        } else if (word == "property") {
            if (specs.empty()) ThrowInvalid("PLY: a property before any element");
            Property p;
            line >> p.type;
            if (p.type == "list") line >> p.list_count >> p.list_item;
            if (!(line >> p.name)) ThrowInvalid("PLY: malformed property line");
            specs.back().properties.push_back(p);
        } else {
            ThrowInvalid("PLY: unexpected header line '" + word + "'");
        }
    }
    PlyMesh mesh;
    for (const ElementSpec& s : specs) {
        for (size_t k = 0; k < s.count; ++k) {
            Vec3 p;
            Rgb b;
            std::vector<uint32_t> list;
            for (const Property& prop : s.properties) {
                if (!prop.list_count.empty()) {
                    const size_t n = ReadIndex(r, prop.list_count, "list length");
                    for (size_t i = 0; i < n; ++i) {
                        list.push_back(uint32_t(ReadIndex(r, prop.list_item, "vertex index")));
                    }
                    continue;
                }
                const float v = float(ReadScalar(r, prop.type));
                if (prop.name == "x") p.x = v;
                if (prop.name == "y") p.y = v;
                if (prop.name == "z") p.z = v;
                if (prop.name == "B_r") b[0] = v;
                if (prop.name == "B_g") b[1] = v;
                if (prop.name == "B_b") b[2] = v;
            }
            if (s.name == "vertex") {
                mesh.positions.push_back(p);
                mesh.vertex_radiosity.push_back(b);
            } else if (s.name == "face") {
                for (uint32_t i : list) {
                    if (i >= mesh.positions.size()) ThrowInvalid("PLY: a face index out of range");
                }
                mesh.faces.push_back(std::move(list));
                mesh.face_radiosity.push_back(b);
            }
        }
    }
    if (!r.done()) ThrowInvalid("PLY: bytes after the last element");
    return mesh;
}

}  // namespace rad
