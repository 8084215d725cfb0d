// File: gltf_writer.h
// The solved mesh as binary glTF 2.0 (.glb), for Blender, three.js and other viewers.
// One mesh, one primitive of triangles (each polygon as a fan), with per vertex:
//   POSITION    float VEC3, scene units;
//   COLOR_0     float VEC3, the tone-mapped solution in linear RGB: B times the PNG's
//               exposure, clamped to [0, 1]. A viewer applies the sRGB curve on display,
//               so the mesh looks like the --png picture;
//   _RADIOSITY  float VEC3, B itself in W/m^2 (an application-specific attribute: glTF
//               readers keep or skip it by name).
// The material is KHR_materials_unlit with base colour 1, so viewers show the vertex
// colours as they are, and single-sided (doubleSided false): the scene's patches are
// one-sided, and a viewer's back-face culling shows a closed room's inside from outside,
// as the PNG does. The exposure is kept in the asset's extras.
//
// A solve's patches are flat, so every patch has vertices of its own unless a neighbour
// has the same B; an adaptive solve writes its leaf mesh (ElementMesh::LeafMesh) with
// the smooth B at its corners, as its PLY does.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "engine/elements.h"
#include "engine/patch_result.h"
#include "engine/scene.h"

namespace rad {

std::string GltfBytes(const Scene& scene, const std::vector<PatchResult>& results);
void WriteGltfFile(const std::string& path, const Scene& scene,
                   const std::vector<PatchResult>& results);

// An adaptive solve's leaf mesh; `results` per element (ElementMesh::Results).
std::string ElementGltfBytes(const ElementMesh& mesh, const std::vector<PatchResult>& results);
void WriteElementGltfFile(const std::string& path, const ElementMesh& mesh,
                          const std::vector<PatchResult>& results);

}  // namespace rad
