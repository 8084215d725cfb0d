#include "service/exporters.h"

#include <sstream>

#include "engine/element_output.h"
#include "engine/error.h"
#include "engine/exr_writer.h"
#include "engine/gltf_writer.h"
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
    return rad::PngBytes(rad::RenderRgb8(scene, caster, results, options), options);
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
    rad::RenderOptions options;
    options.width = width;
    options.height = height;
    return rad::ElementPngBytes(caster, mesh, results, /*flat=*/false, options);
}

std::string ExportElementPly(const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results) {
    return rad::ElementPlyBytes(mesh, results);
}

std::string ExportGltf(const rad::Scene& scene, const std::vector<rad::PatchResult>& results) {
    return rad::GltfBytes(scene, results);
}

std::string ExportExr(const rad::Scene& scene, const rad::RayCaster& caster,
                      const std::vector<rad::PatchResult>& results, int width, int height) {
    rad::RenderOptions options;
    options.width = width;
    options.height = height;
    return rad::SolutionExrBytes(scene, caster, results, options);
}

std::string ExportElementGltf(const rad::ElementMesh& mesh,
                              const std::vector<rad::PatchResult>& results) {
    return rad::ElementGltfBytes(mesh, results);
}

std::string ExportElementExr(const rad::RayCaster& caster, const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results, int width,
                             int height) {
    rad::RenderOptions options;
    options.width = width;
    options.height = height;
    return rad::ElementExrBytes(caster, mesh, results, /*flat=*/false, options);
}

}  // namespace rad::service
