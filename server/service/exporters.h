// File: exporters.h
// A solve's estimate written as a file, in memory, for ExportResult: the CSV and the PNG
// of `radiosity solve` and a PLY mesh with per-vertex colours (the engine's own writers,
// so the bytes are the same as offline), and the same three of an adaptive solve
// (element_output.h), as `radiosity solve --adaptive` writes them; glTF and EXR too.
#pragma once

#include <string>
#include <vector>

#include "engine/elements.h"
#include "engine/patch_result.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"

namespace rad::service {

std::string ExportCsv(const rad::Scene& scene,
                      const std::vector<rad::PatchResult>& results);

// Renders with rad::RenderRgb8 (the scene's camera, or the default one) and encodes PNG.
std::string ExportPng(const rad::Scene& scene, const rad::RayCaster& caster,
                      const std::vector<rad::PatchResult>& results, int width,
                      int height);

// rad::PlyBytes: binary little-endian PLY, one flat-coloured polygon per patch.
std::string ExportPly(const rad::Scene& scene,
                      const std::vector<rad::PatchResult>& results,
                      const std::string& comment);

// Adaptive solves; `results` per element (ElementMesh::Results). rad::WriteElementCsv.
std::string ExportElementCsv(const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results);
// rad::WriteElementPng, smooth, from the scene's camera; `caster` is the mesh's scene's.
std::string ExportElementPng(const rad::RayCaster& caster, const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results, int width,
                             int height);
// rad::ElementPlyBytes without a comment of its own, so that the bytes are the offline
// command's.
std::string ExportElementPly(const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results);

// rad::GltfBytes and rad::SolutionExrBytes (gltf_writer.h, exr_writer.h), and the same
// of an adaptive solve (the leaf mesh; the smooth picture), as `radiosity solve` writes.
std::string ExportGltf(const rad::Scene& scene, const std::vector<rad::PatchResult>& results);
std::string ExportExr(const rad::Scene& scene, const rad::RayCaster& caster,
                      const std::vector<rad::PatchResult>& results, int width, int height);
std::string ExportElementGltf(const rad::ElementMesh& mesh,
                              const std::vector<rad::PatchResult>& results);
std::string ExportElementExr(const rad::RayCaster& caster, const rad::ElementMesh& mesh,
                             const std::vector<rad::PatchResult>& results, int width,
                             int height);

}  // namespace rad::service
