// File: output.h
// What a solve writes: the per-patch CSV, a picture of the solution, and a PLY mesh of
// it (glTF and EXR: gltf_writer.h, exr_writer.h). The command line and the service's exports both use these, so a file is the same
// bytes whichever front end wrote it.
//
// CSV: a header line, then one row per patch in patch order:
//   patch,face,area,B_r,B_g,B_b,var_r,var_g,var_b
// `face` is the 0-based source face in input order, `area` in scene units squared, B the
// radiosity (W/m^2) and var the estimated variance of that B. Numbers are written in the
// shortest form that reads back to the same double, so equal results give equal bytes.
#pragma once

#include <functional>
#include <istream>
#include <ostream>
#include <string>
#include <string_view>
#include <vector>

#include "engine/patch_result.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"

namespace rad {

// Writes `bytes` to the file at `path`, replacing what it held. Every writer of a file
// goes through it. A file that cannot be written is a failure of the machine, not of the
// request: throws rad::Error kInternal naming the path and the operating system's reason,
// e.g. "cannot write /no/such/dir/x.csv: No such file or directory".
void WriteFileBytes(const std::string& path, std::string_view bytes);

void WriteCsv(std::ostream& out, const Scene& scene,
              const std::vector<PatchResult>& results);
// Writes the CSV to a file; throws rad::Error kInternal if it cannot be written.
void WriteCsvFile(const std::string& path, const Scene& scene,
                  const std::vector<PatchResult>& results);
// Reads a CSV written by WriteCsv for `scene` (one row per patch, in order); throws
// rad::Error naming the line of anything malformed or a patch count that does not fit.
std::vector<PatchResult> ReadCsvFile(const std::string& path, const Scene& scene);
// The same from a stream; `name` stands for the file in messages ("result file NAME:3").
std::vector<PatchResult> ReadCsv(std::istream& in, const std::string& name, const Scene& scene);
// The reflected radiosity b = B - E of such a file (what radiosity-driven:RESULT.csv
// survival follows).
std::vector<RgbD> ReadReflectedCsv(const std::string& path, const Scene& scene);

struct RenderOptions {
    int width = 512, height = 512;
    int samples_per_axis = 2;  // supersampling: samples_per_axis^2 rays per pixel
};

// The pictures' tone map: the exposure that maps the area-weighted mean luminance of the
// non-emitting patches to 0.25, and the sRGB transfer curve to 8 bits.
float Exposure(const Scene& scene, const std::vector<PatchResult>& results);
unsigned char ToSrgb8(float linear);

// A camera that frames the whole scene from its +z side (used when the scene has none).
Camera DefaultCamera(const Scene& scene);

// What a picture shows at a point of a patch: its radiosity B there.
using Shader = std::function<RgbD(uint32_t patch, const Vec3& point)>;
// Renders the scene from its camera (or the default one) with `shade`, scaled by
// `exposure` and sRGB encoded; back faces are see-through.
std::vector<unsigned char> RenderShaded(const Scene& scene, const RayCaster& caster,
                                        float exposure, const Shader& shade,
                                        const RenderOptions& options);
// The same picture before the tone map: linear RGB floats, rows from the top, the shaded
// B times `scale` (1 keeps the radiosity in W/m^2; RenderShaded's exposure gives the
// PNG's values before its sRGB curve). The EXR output (exr_writer.h) is this picture.
std::vector<float> RenderLinear(const Scene& scene, const RayCaster& caster, float scale,
                                const Shader& shade, const RenderOptions& options);
// Encodes an RGB8 image of options.width x options.height as PNG; throws rad::Error
// kInternal on failure.
std::string PngBytes(const std::vector<unsigned char>& image, const RenderOptions& options);

// Renders patches flat-shaded with their radiosity B from the scene's camera (or the
// default one). Back faces are see-through, so a closed box shows its inside. Exposure
// maps the area-weighted mean B of the non-emitting patches to mid grey; sRGB encoded.
std::vector<unsigned char> RenderRgb8(const Scene& scene, const RayCaster& caster,
                                      const std::vector<PatchResult>& results,
                                      const RenderOptions& options);
// Writes the rendering as a PNG file; throws rad::Error kInternal if it cannot be
// written.
void WritePng(const std::string& path, const Scene& scene, const RayCaster& caster,
              const std::vector<PatchResult>& results, const RenderOptions& options = {});

// Binary little-endian PLY. Every patch is one polygon with vertices of its own (patches
// are flat-shaded, so neighbours do not share colours), each coloured with the patch's B
// under the PNG's exposure and sRGB curve, so the mesh looks like the picture, and
// carrying B itself as float properties B_r B_g B_b, on every vertex and every face. A
// non-empty `comment` becomes the header's first comment line.
std::string PlyBytes(const Scene& scene, const std::vector<PatchResult>& results,
                     const std::string& comment = "");
// Writes PlyBytes to a file; throws rad::Error if it cannot be written.
void WritePlyFile(const std::string& path, const Scene& scene,
                  const std::vector<PatchResult>& results,
                  const std::string& comment = "");

}  // namespace rad
