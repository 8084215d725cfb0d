// File: exporters.h
// A solve's estimate written as a file, in memory, for ExportResult: the CSV and the PNG
// of `radiosity solve` and a PLY mesh with per-vertex colours (the engine's own writers,
// so the bytes are the same as offline).
#pragma once

#include <string>
#include <vector>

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

}  // namespace rad::service
