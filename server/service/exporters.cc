#include "service/exporters.h"

#include <stb_image_write.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <sstream>

#include "engine/error.h"
#include "engine/output.h"

namespace rad::service {
namespace {

template <typename T>
void Append(std::string* out, T value) {
    char bytes[sizeof(T)];
    std::memcpy(bytes, &value, sizeof(T));
    out->append(bytes, sizeof(T));
}

}  // namespace

std::string ExportCsv(const rad::Scene& scene,
                      const std::vector<rad::PatchResult>& results) {
    std::ostringstream out;
    rad::WriteCsv(out, scene, results);
    return std::move(out).str();
}

std::string ExportPng(const rad::Scene& scene, const rad::RayCaster& caster,
                      const std::vector<rad::PatchResult>& results, int width,
                      int height) {
    rad::RenderOptions options;
    options.width = width;
    options.height = height;
    std::vector<unsigned char> pixels = rad::RenderRgb8(scene, caster, results, options);
    std::string png;
    auto sink = [](void* context, void* data, int size) {
        static_cast<std::string*>(context)->append(static_cast<const char*>(data), size);
    };
    if (!stbi_write_png_to_func(sink, &png, width, height, 3, pixels.data(), width * 3)) {
        throw rad::Error(ErrorCode::kInternal, "PNG encoding failed");
    }
    return png;
}

std::string ExportPly(const rad::Scene& scene,
                      const std::vector<rad::PatchResult>& results,
                      const std::string& comment) {
    static_assert(std::endian::native == std::endian::little,
                  "the PLY writer copies little-endian values as they are in memory");
    const float exposure = rad::Exposure(scene, results);
    size_t vertices = 0;
    uint32_t widest = 0;
    for (const rad::Patch& p : scene.patches()) {
        vertices += p.vertex_count;
        widest = std::max(widest, p.vertex_count);
    }
    const bool short_lists = widest <= 255;
    std::ostringstream header;
    header << "ply\nformat binary_little_endian 1.0\n";
    if (!comment.empty()) header << "comment " << comment << "\n";
    header << "comment vertex colours: patch radiosity B, exposure " << exposure
           << ", sRGB\n"
           << "element vertex " << vertices << "\n"
           << "property float x\nproperty float y\nproperty float z\n"
           << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
           << "element face " << scene.num_patches() << "\n"
           << "property list " << (short_lists ? "uchar" : "uint")
           << " uint vertex_indices\n"
           << "end_header\n";
    std::string out = std::move(header).str();
    out.reserve(out.size() + vertices * 15 + scene.num_patches() * (1 + 4 * 4));
    const std::vector<rad::Vec3>& v = scene.vertices();
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        const rad::Patch& p = scene.patch(i);
        unsigned char rgb[3];
        for (int c = 0; c < 3; ++c)
            rgb[c] = rad::ToSrgb8(float(results[i].radiosity[c]) * exposure);
        for (uint32_t k = 0; k < p.vertex_count; ++k) {
            const rad::Vec3& x = v[p.first_vertex + k];
            Append(&out, x.x);
            Append(&out, x.y);
            Append(&out, x.z);
            out.append(reinterpret_cast<const char*>(rgb), 3);
        }
    }
    uint32_t next = 0;
    for (const rad::Patch& p : scene.patches()) {
        if (short_lists) {
            Append(&out, uint8_t(p.vertex_count));
        } else {
            Append(&out, p.vertex_count);
        }
        for (uint32_t k = 0; k < p.vertex_count; ++k) Append(&out, next++);
    }
    return out;
}

}  // namespace rad::service
