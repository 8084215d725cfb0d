// File: gltf_loader.h
// glTF 2.0 input (.gltf and .glb), parsed by tinygltf. Every triangle of every mesh
// primitive the scene's node tree reaches, under its node's world transform, is one face.
// The material gives the face its reflectance R (baseColorFactor, times the mean of
// baseColorTexture over the triangle where one is given) and its emitted radiosity E
// (emissiveFactor x KHR_materials_emissive_strength, read as W/m^2, as OBJ's Ke). What a
// radiosity solution cannot use (metalness, roughness, normals, other textures, lights,
// cameras, animation) is ignored, with one warning per kind that changes the picture. As
// the OBJ loader, it names the file, the node, mesh and primitive and what is wrong, and
// returns no scene unless the whole input is valid.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "engine/scene.h"

namespace rad {

// Returns the bytes of a file the glTF names by a relative uri (an external buffer or
// image), or nullopt when there is none.
using GltfFileReader = std::function<std::optional<std::string>(const std::string& uri)>;

// True for names ending in .gltf or .glb (any case): the scenes this loader reads.
bool IsGltfName(std::string_view name);

// Loads a glTF (JSON text, .gltf) or a binary glTF (.glb; told apart by the GLB magic,
// not the name). `name` is used in messages (e.g. the upload's file name).
Scene LoadGltfFromBytes(const std::string& name, const std::string& bytes,
                        const GltfFileReader& read_file, const BuildOptions& options);

// Loads a glTF file; external buffers and images are looked up beside it.
Scene LoadGltfFile(const std::string& path, const BuildOptions& options);

}  // namespace rad
