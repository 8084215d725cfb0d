#include "service/exporters.h"

#include <stb_image_write.h>

#include <sstream>

#include "engine/error.h"
#include "engine/output.h"

namespace rad::service {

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
    return rad::PlyBytes(scene, results, comment);
}

}  // namespace rad::service
