// File: exr_writer.h
// The picture of a solution in linear HDR: the camera and pixels of the PNG (output.h,
// RenderLinear) kept as 32-bit float R G B before the exposure and the sRGB curve, so a
// pixel holds the radiosity B (W/m^2) of what it sees, averaged over its samples, and the
// solution's values survive into tools that read OpenEXR. Written and read with OpenEXR
// 3 (ZIP compression, lossless), in memory, so the CLI and the service's export share the
// bytes.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "engine/elements.h"
#include "engine/output.h"
#include "engine/patch_result.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"

namespace rad {

// Encodes linear RGB floats (options.width x options.height, rows from the top) as EXR
// with FLOAT channels R, G, B; throws rad::Error kInternal on failure.
std::string ExrBytes(const std::vector<float>& rgb, int width, int height);

// A decoded EXR's R, G, B channels as floats, rows from the top.
struct ExrImage {
    int width = 0, height = 0;
    std::vector<float> rgb;
};
// Reads an EXR with R, G and B channels (any pixel type; OpenEXR converts to float).
// Throws rad::Error kInvalidArgument naming what is wrong.
ExrImage ReadExr(std::string_view bytes);

// The flat picture of a solve (each patch its B), as --png shows it, unscaled.
std::string SolutionExrBytes(const Scene& scene, const RayCaster& caster,
                             const std::vector<PatchResult>& results,
                             const RenderOptions& options = {});
// An adaptive solve's picture, smooth or flat, as ElementPngBytes shows it, unscaled.
std::string ElementExrBytes(const RayCaster& caster, const ElementMesh& mesh,
                            const std::vector<PatchResult>& results, bool flat,
                            const RenderOptions& options = {});

}  // namespace rad
