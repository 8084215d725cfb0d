#include "service/exporters.h"

#include <stb_image_write.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/element_output.h"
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

std::string ExportElementCsv(const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results) {
    std::ostringstream out;
    rad::WriteElementCsv(out, mesh, results);
    return std::move(out).str();
}

std::string ExportElementPng(const rad::RayCaster& caster, const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results, int width,
                             int height) {
    // The engine writes an adaptive solve's picture only to a file, so it goes through a
    // private temporary one: the same function as offline gives the same bytes.
    std::string path =
        (std::filesystem::temp_directory_path() / "radiosity-export-XXXXXX").string();
    const int fd = mkstemp(path.data());
    if (fd < 0) {
        throw rad::Error(ErrorCode::kInternal,
                         "cannot create a temporary file for the PNG in " +
                             std::filesystem::temp_directory_path().string() + ": " +
                             std::strerror(errno));
    }
    close(fd);
    struct Remove {
        const std::string& path;
        ~Remove() { std::remove(path.c_str()); }
    } remove{path};
    rad::RenderOptions options;
    options.width = width;
    options.height = height;
    rad::WriteElementPng(path, caster, mesh, results, /*flat=*/false, options);
    std::ifstream in(path, std::ios::binary);
    std::ostringstream png;
    png << in.rdbuf();
    if (!in) {
        throw rad::Error(ErrorCode::kInternal, "cannot read back the PNG from " + path);
    }
    return std::move(png).str();
}

std::string ExportElementPly(const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results) {
    return rad::ElementPlyBytes(mesh, results);
}

}  // namespace rad::service
