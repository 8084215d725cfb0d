#include "engine/gltf_writer.h"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cstdint>
#include <map>
#include <span>
#include <sstream>
#include <tuple>

#include "engine/element_output.h"
#include "engine/output.h"
#include "engine/write_util.h"

namespace rad {
namespace {

using write_util::AppendBytes;

// The triangles to write: vertices shared where position and value agree.
class MeshBuilder {
  public:
    // Adds a convex polygon with the radiosity at each of its points, as a fan.
    void AddPolygon(std::span<const Vec3> points, std::span<const RgbD> values) {
        std::vector<uint32_t> ids;
        for (size_t k = 0; k < points.size(); ++k) {
            const Vec3& p = points[k];
            const Rgb v(values[k]);
            const Key key{p.x, p.y, p.z, v[0], v[1], v[2]};
            auto [it, added] = index_.try_emplace(key, uint32_t(positions_.size()));
            if (added) positions_.push_back(p), values_.push_back(v);
            ids.push_back(it->second);
        }
        for (size_t k = 1; k + 1 < ids.size(); ++k) {
            indices_.insert(indices_.end(), {ids[0], ids[k], ids[k + 1]});
        }
    }

    std::string Glb(float exposure) const;

  private:
    using Key = std::tuple<float, float, float, float, float, float>;
    std::map<Key, uint32_t> index_;
    std::vector<Vec3> positions_;
    std::vector<Rgb> values_;
    std::vector<uint32_t> indices_;
};

// A float as JSON text that reads back to exactly that float (its double value in the
// shortest form), so that the accessor bounds match the data bit for bit.
std::string Number(float v) {
    char buf[32];
    auto [end, ec] = std::to_chars(buf, buf + sizeof(buf), double(v));
    return std::string(buf, end);
}

std::string MeshBuilder::Glb(float exposure) const {
    static_assert(std::endian::native == std::endian::little,
                  "the glTF writer copies little-endian values as they are in memory");
    const size_t n = positions_.size();
    std::string bin;
    Vec3 lo = positions_.empty() ? Vec3() : positions_[0], hi = lo;
    for (const Vec3& p : positions_) {
        lo = Min(lo, p), hi = Max(hi, p);
        AppendBytes(&bin, p.x), AppendBytes(&bin, p.y), AppendBytes(&bin, p.z);
    }
    for (const Rgb& v : values_) {
        for (int c = 0; c < 3; ++c) AppendBytes(&bin, std::clamp(v[c] * exposure, 0.0f, 1.0f));
    }
    for (const Rgb& v : values_) {
        for (int c = 0; c < 3; ++c) AppendBytes(&bin, v[c]);
    }
    for (uint32_t i : indices_) AppendBytes(&bin, i);
    const size_t vec3_bytes = 12 * n;

    std::ostringstream j;
    j << R"({"asset":{"version":"2.0","generator":"radiosity"},)"
      << R"("extensionsUsed":["KHR_materials_unlit"],"scene":0,"scenes":[{"nodes":[0]}],)"
      << R"("nodes":[{"name":"radiosity solution","mesh":0}],)"
      << R"("meshes":[{"name":"radiosity solution","primitives":[{"attributes":)"
      << R"({"POSITION":0,"COLOR_0":1,"_RADIOSITY":2},"indices":3,"material":0,"mode":4}]}],)"
      << R"("materials":[{"name":"vertex colour, unlit","pbrMetallicRoughness":)"
      << R"({"baseColorFactor":[1,1,1,1],"metallicFactor":0,"roughnessFactor":1},)"
      << R"("extensions":{"KHR_materials_unlit":{}}}],)"
      << R"("accessors":[)"
      << R"({"bufferView":0,"componentType":5126,"count":)" << n << R"(,"type":"VEC3","min":[)"
      << Number(lo.x) << "," << Number(lo.y) << "," << Number(lo.z) << R"(],"max":[)"
      << Number(hi.x) << "," << Number(hi.y) << "," << Number(hi.z) << "]},"
      << R"({"bufferView":1,"componentType":5126,"count":)" << n << R"(,"type":"VEC3"},)"
      << R"({"bufferView":2,"componentType":5126,"count":)" << n << R"(,"type":"VEC3"},)"
      << R"({"bufferView":3,"componentType":5125,"count":)" << indices_.size()
      << R"(,"type":"SCALAR"}],)"
      << R"("bufferViews":[)";
    for (int k = 0; k < 3; ++k) {
        j << R"({"buffer":0,"byteOffset":)" << k * vec3_bytes << R"(,"byteLength":)"
          << vec3_bytes << R"(,"target":34962},)";
    }
    j << R"({"buffer":0,"byteOffset":)" << 3 * vec3_bytes << R"(,"byteLength":)"
      << 4 * indices_.size() << R"(,"target":34963}],)"
      << R"("buffers":[{"byteLength":)" << bin.size() << "}],"
      << R"("extras":{"exposure":)" << Number(exposure)
      << R"(,"COLOR_0":"linear RGB: radiosity B times exposure, clamped to [0, 1]",)"
      << R"("_RADIOSITY":"radiosity B, W/m^2"}})";
    std::string json = std::move(j).str();

    // GLB (glTF 2.0, 4.4): a 12-byte header, the JSON chunk padded with spaces and the
    // binary chunk padded with zeros, each to 4 bytes.
    json.resize((json.size() + 3) / 4 * 4, ' ');
    bin.resize((bin.size() + 3) / 4 * 4, '\0');
    std::string out;
    out.reserve(12 + 8 + json.size() + 8 + bin.size());
    out += "glTF";
    AppendBytes(&out, uint32_t(2));
    AppendBytes(&out, uint32_t(12 + 8 + json.size() + 8 + bin.size()));
    AppendBytes(&out, uint32_t(json.size()));
    out += "JSON";
    out += json;
    AppendBytes(&out, uint32_t(bin.size()));
    out.append("BIN\0", 4);
    out += bin;
    return out;
}

}  // namespace

std::string GltfBytes(const Scene& scene, const std::vector<PatchResult>& results) {
    MeshBuilder mesh;
    std::vector<RgbD> values;
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        const Patch& p = scene.patch(i);
        values.assign(p.vertex_count, results[i].radiosity);
        mesh.AddPolygon({scene.vertices().data() + p.first_vertex, p.vertex_count}, values);
    }
    return mesh.Glb(Exposure(scene, results));
}

void WriteGltfFile(const std::string& path, const Scene& scene,
                   const std::vector<PatchResult>& results) {
    WriteFileBytes(path, GltfBytes(scene, results));
}

std::string ElementGltfBytes(const ElementMesh& mesh, const std::vector<PatchResult>& results) {
    MeshBuilder out;
    for (const ElementMesh::MeshFace& f : mesh.LeafMesh(results, mesh.Smooth(results))) {
        out.AddPolygon(f.points, f.values);
    }
    return out.Glb(ElementExposure(mesh, results));
}

void WriteElementGltfFile(const std::string& path, const ElementMesh& mesh,
                          const std::vector<PatchResult>& results) {
    WriteFileBytes(path, ElementGltfBytes(mesh, results));
}

}  // namespace rad
