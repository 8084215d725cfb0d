#include "engine/obj_loader.h"

#include <tiny_obj_loader.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>
#include <vector>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/file_util.h"
#include "engine/gltf_loader.h"

namespace rad {
namespace {

std::vector<std::string_view> Tokens(std::string_view line) {
    std::vector<std::string_view> out;
    size_t i = 0;
    while (i < line.size()) {
        while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r'))
            ++i;
        size_t j = i;
        while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r')
            ++j;
        if (j > i) out.push_back(line.substr(i, j - i));
        i = j;
    }
    return out;
}

// Splits text into lines with comments removed; calls fn(line_number, tokens). A line
// ends at "\n", "\r\n" or a lone "\r", as in tinyobjloader's reader: the checks here must
// see the lines it parses, or a vertex counted here would be none there (a fuzzed input
// with "v\r" made the loader read before its vertex array).
template <typename Fn>
void ForEachLine(const std::string& text, Fn fn) {
    size_t start = 0;
    int number = 0;
    while (start <= text.size()) {
        size_t end = text.find_first_of("\r\n", start);
        if (end == std::string::npos) end = text.size();
        std::string_view line(text.data() + start, end - start);
        ++number;
        if (size_t hash = line.find('#'); hash != std::string_view::npos) {
            line = line.substr(0, hash);
        }
        auto tokens = Tokens(line);
        if (!tokens.empty()) fn(number, tokens);
        if (end == text.size()) break;
        start = end + (text.compare(end, 2, "\r\n") == 0 ? 2 : 1);
    }
}

bool ParseFinite(std::string_view token, double* value) {
    std::string s(token);
    char* end = nullptr;
    errno = 0;
    double v = std::strtod(s.c_str(), &end);
    if (end != s.c_str() + s.size() || errno == ERANGE || !std::isfinite(v)) return false;
    *value = v;
    return true;
}

std::string At(const std::string& file, int line) {
    return file + ":" + std::to_string(line);
}

// Checks that `count` numbers follow the keyword on a line (Kd/Ke may give 1 or 3).
void CheckNumbers(const std::string& file, int line,
                  const std::vector<std::string_view>& t, size_t min_count,
                  size_t max_count, const char* what) {
    size_t n = t.size() - 1;
    if (n < min_count || n > max_count) {
        ThrowInvalid(At(file, line) + ": " + what + " needs " +
                     std::to_string(min_count) +
                     (min_count == max_count ? "" : " to " + std::to_string(max_count)) +
                     " numbers, found " + std::to_string(n));
    }
    for (size_t i = 1; i < t.size(); ++i) {
        double v;
        if (!ParseFinite(t[i], &v)) {
            ThrowInvalid(At(file, line) + ": " + what + " value '" + std::string(t[i]) +
                         "' is not a finite number");
        }
    }
}

// Line numbers the parser does not keep, and the syntax checks it does not make.
struct ObjIndex {
    std::vector<int> face_lines;  // line of each `f`, in order
    std::map<std::string, std::string> mtl_where;
};

ObjIndex ScanObj(const std::string& name, const std::string& text) {
    ObjIndex index;
    long vertices = 0;
    ForEachLine(text, [&](int line, const std::vector<std::string_view>& t) {
        if (t[0] == "v") {
            // 3 coordinates, optionally w or an RGB vertex colour after them.
            CheckNumbers(name, line, t, 3, 6, "vertex");
            ++vertices;
        } else if (t[0] == "f") {
            if (t.size() < 4) {
                ThrowInvalid(At(name, line) + ": face has " +
                             std::to_string(t.size() - 1) +
                             " vertices; a face needs at least 3");
            }
            for (size_t i = 1; i < t.size(); ++i) {
                std::string_view ref = t[i].substr(0, t[i].find('/'));
                char* end = nullptr;
                std::string s(ref);
                long k = std::strtol(s.c_str(), &end, 10);
                if (s.empty() || end != s.c_str() + s.size() || k == 0) {
                    ThrowInvalid(At(name, line) + ": bad vertex reference '" +
                                 std::string(t[i]) + "'");
                }
                long resolved = k > 0 ? k : vertices + 1 + k;
                if (resolved < 1 || resolved > vertices) {
                    ThrowInvalid(At(name, line) + ": face refers to vertex " +
                                 std::string(ref) + " but only " +
                                 std::to_string(vertices) +
                                 " vertices are defined before it");
                }
            }
            index.face_lines.push_back(line);
        }
    });
    return index;
}

void ScanMtl(const std::string& file, const std::string& text, ObjIndex* index) {
    ForEachLine(text, [&](int line, const std::vector<std::string_view>& t) {
        if (t[0] == "newmtl") {
            if (t.size() < 2) ThrowInvalid(At(file, line) + ": newmtl without a name");
            index->mtl_where[std::string(t[1])] = At(file, line);
        } else if (t[0] == "Kd" || t[0] == "Ke") {
            if (t.size() > 1 && (t[1] == "spectral" || t[1] == "xyz")) {
                ThrowInvalid(At(file, line) + ": only RGB " + std::string(t[0]) +
                             " values are supported");
            }
            CheckNumbers(file, line, t, 1, 3,
                         t[0] == "Kd" ? "Kd (reflectance)" : "Ke (emission)");
        }
    });
}

// The material libraries one OBJ may name. tinyobjloader reads a name once, but names
// that differ may be one file (the service also looks a name up by its last component),
// so without a bound a file of short mtllib lines with distinct names would parse one
// large MTL file once per line.
constexpr size_t kMaxMtlLibraries = 64;

// Serves MTL files to tinyobjloader from the caller's reader, checking each one first.
class CheckedMtlReader : public tinyobj::MaterialReader {
  public:
    CheckedMtlReader(const MtlReader& read, ObjIndex* index)
        : read_(read), index_(index) {}
    bool operator()(const std::string& name, std::vector<tinyobj::material_t>* materials,
                    std::map<std::string, int>* map, std::string* warn,
                    std::string* err) override {
        if (++asked_ > kMaxMtlLibraries) return false;  // LoadObjFromText says why
        std::optional<std::string> text = read_(name);
        if (!text) {
            missing_.push_back(name);
            return false;
        }
        ScanMtl(name, *text, index_);
        std::istringstream in(*text);
        tinyobj::LoadMtl(map, materials, &in, warn, err);
        return true;
    }
    const std::vector<std::string>& missing() const { return missing_; }
    bool too_many() const { return asked_ > kMaxMtlLibraries; }

  private:
    const MtlReader& read_;
    ObjIndex* index_;
    std::vector<std::string> missing_;
    size_t asked_ = 0;
};

// Reads a string in place: an std::istringstream would copy it first, and an uploaded
// OBJ file's text may be hundreds of MiB.
class TextBuf : public std::streambuf {
  public:
    explicit TextBuf(const std::string& text) {
        char* begin = const_cast<char*>(text.data());  // only ever read
        setg(begin, begin, begin + text.size());
    }
};

}  // namespace

Scene LoadObjFromText(const std::string& name, const std::string& obj_text,
                      const MtlReader& read_mtl, const BuildOptions& options) {
    ObjIndex index = ScanObj(name, obj_text);

    tinyobj::attrib_t attrib;
    std::vector<tinyobj::shape_t> shapes;
    std::vector<tinyobj::material_t> materials;
    std::string warn, err;
    CheckedMtlReader mtl(read_mtl, &index);
    TextBuf text(obj_text);
    std::istream in(&text);
    bool ok = tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &in, &mtl,
                               /*triangulate=*/false);
    if (mtl.too_many()) {
        ThrowInvalid(name + ": more than " + std::to_string(kMaxMtlLibraries) +
                     " material libraries (mtllib names)");
    }
    if (!mtl.missing().empty()) {
        throw Error(ErrorCode::kNotFound, name + ": material library '" +
                                              mtl.missing()[0] + "' (mtllib) not found");
    }
    if (!ok || !err.empty()) {
        ThrowInvalid(name + ": " + (err.empty() ? "not a valid OBJ file" : err));
    }

    SceneBuilder builder(name, options.max_patches);
    std::vector<uint32_t> material_index;
    for (const auto& m : materials) {
        auto where = index.mtl_where.count(m.name) ? index.mtl_where[m.name] : name;
        material_index.push_back(
            builder.AddMaterial({m.name, Rgb(m.diffuse[0], m.diffuse[1], m.diffuse[2]),
                                 Rgb(m.emission[0], m.emission[1], m.emission[2])},
                                where));
    }

    size_t face = 0;
    std::vector<Vec3> polygon;
    for (const auto& shape : shapes) {
        size_t offset = 0;
        for (size_t f = 0; f < shape.mesh.num_face_vertices.size(); ++f, ++face) {
            size_t count = shape.mesh.num_face_vertices[f];
            if (face >= index.face_lines.size()) {
                throw Error(ErrorCode::kInternal, name + ": parser face count mismatch");
            }
            std::string where = At(name, index.face_lines[face]);
            polygon.clear();
            if (offset + count > shape.mesh.indices.size()) {
                throw Error(ErrorCode::kInternal, where + ": parser index count mismatch");
            }
            for (size_t k = 0; k < count; ++k) {
                int vi = shape.mesh.indices[offset + k].vertex_index;
                // ScanObj checked every reference against the vertices before it; this
                // only guards the arrays should tinyobjloader read the line otherwise.
                if (vi < 0 || size_t(vi) >= attrib.vertices.size() / 3) {
                    ThrowInvalid(where + ": face refers to a vertex that is not defined");
                }
                polygon.emplace_back(attrib.vertices[3 * vi], attrib.vertices[3 * vi + 1],
                                     attrib.vertices[3 * vi + 2]);
            }
            offset += count;
            int mat = shape.mesh.material_ids[f];
            if (mat < 0 || size_t(mat) >= material_index.size()) {
                ThrowInvalid(where +
                             ": face has no material (no usemtl before it, or "
                             "its material is not defined in any mtllib)");
            }
            builder.AddFace(polygon, material_index[mat], where);
        }
    }
    if (face != index.face_lines.size()) {
        throw Error(ErrorCode::kInternal, name + ": parser face count mismatch");
    }
    // A file's faces are measured more finely than the built-in scenes' (BuildOptions).
    BuildOptions checked = options;
    checked.warp_tolerance = std::min(options.warp_tolerance, 1e-3);
    return std::move(builder).Build(checked);
}

Scene LoadObjFile(const std::string& path, const BuildOptions& options) {
    std::optional<std::string> text = ReadWholeFile(path);
    if (!text) throw Error(ErrorCode::kNotFound, path + ": cannot open scene file");
    std::filesystem::path dir = std::filesystem::path(path).parent_path();
    return LoadObjFromText(
        path, *text, [&](const std::string& mtl) { return ReadWholeFile(dir / mtl); },
        options);
}

Scene LoadSceneFromBytes(const std::string& name, const std::string& bytes,
                         const MtlReader& read_file, const BuildOptions& options) {
    if (IsGltfName(name)) return LoadGltfFromBytes(name, bytes, read_file, options);
    return LoadObjFromText(name, bytes, read_file, options);
}

Scene LoadScene(const std::string& spec, const BuildOptions& options) {
    if (IsBuiltinSpec(spec)) return MakeBuiltinScene(spec, options);
    if (IsGltfName(spec)) return LoadGltfFile(spec, options);
    return LoadObjFile(spec, options);
}

}  // namespace rad
