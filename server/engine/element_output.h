// File: element_output.h
// What an adaptive solve writes (elements.h): its leaves as CSV rows, the leaf mesh as a
// PLY with the smooth vertex radiosity, and pictures, smooth or flat. Also the reader of
// the PLY files this engine writes, for tests and tools that measure them.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <string_view>
#include <vector>

#include "engine/elements.h"
#include "engine/output.h"
#include "engine/ray_caster.h"

namespace rad {

// One row per leaf, in element order:
//   element,parent,patch,level,area,B_r,B_g,B_b,var_r,var_g,var_b
// (`parent` empty for a top cell; numbers in the shortest form that reads back exactly).
// `results` are per element, as ElementMesh::Results gives them.
void WriteElementCsv(std::ostream& out, const ElementMesh& mesh,
                     const std::vector<PatchResult>& results);
void WriteElementCsvFile(const std::string& path, const ElementMesh& mesh,
                         const std::vector<PatchResult>& results);

// Binary little-endian PLY of the leaf mesh (ElementMesh::LeafMesh): per vertex x y z,
// the sRGB colour of the smooth B under the PNG's exposure, and B_r B_g B_b (float); per
// face the vertex list and the leaf's own B_r B_g B_b. Points of neighbouring leaves with
// the same position and value are one vertex, so the mesh is connected wherever the
// picture is continuous.
std::string ElementPlyBytes(const ElementMesh& mesh, const std::vector<PatchResult>& results,
                            const std::string& comment = "");
void WriteElementPlyFile(const std::string& path, const ElementMesh& mesh,
                         const std::vector<PatchResult>& results,
                         const std::string& comment = "");

// A picture of an adaptive solve from the scene's camera: smooth (the interpolated B of
// ElementMesh::Smooth, Gouraud-like), or each leaf flat with its own B.
std::string ElementPngBytes(const RayCaster& caster, const ElementMesh& mesh,
                            const std::vector<PatchResult>& results, bool flat,
                            const RenderOptions& options = {});
void WriteElementPng(const std::string& path, const RayCaster& caster,
                     const ElementMesh& mesh, const std::vector<PatchResult>& results,
                     bool flat, const RenderOptions& options = {});

// The pictures' exposure for an adaptive solve: Exposure over each patch's
// area-weighted mean of its leaves (what the PNG, the PLY and the glTF colours use).
float ElementExposure(const ElementMesh& mesh, const std::vector<PatchResult>& results);

// A PLY mesh as this engine writes it (PlyBytes, ElementPlyBytes).
struct PlyMesh {
    std::vector<Vec3> positions;
    std::vector<Rgb> vertex_radiosity;
    std::vector<std::vector<uint32_t>> faces;
    std::vector<Rgb> face_radiosity;
};
// Reads binary little-endian PLY with vertex properties x y z (float), optional uchar
// red green blue, float B_r B_g B_b, and faces of a uchar or uint list of uint indices
// and float B_r B_g B_b. Throws rad::Error naming what is malformed.
PlyMesh ReadPly(std::string_view bytes);

}  // namespace rad
