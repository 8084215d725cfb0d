// File: obj_loader.h
// Wavefront OBJ + MTL input. Kd is the reflectance R and Ke the emitted radiosity E
// (W/m^2) of a material; every other MTL field (Ks, Ns, Ni, illum, maps) is ignored,
// because a radiosity solution is purely diffuse. Each `f` statement is one face, a
// convex polygon, and one patch unless subdivision is asked for. Parsing is
// tinyobjloader's; this loader adds what a user needs to fix a file: every error names
// the file, the line and what is wrong, and no scene is returned unless the whole input
// is valid.
#pragma once

#include <functional>
#include <optional>
#include <string>

#include "engine/scene.h"

namespace rad {

// Returns the text of the named MTL file (as written after `mtllib`), or nullopt when it
// does not exist.
using MtlReader = std::function<std::optional<std::string>(const std::string& name)>;

// Loads an OBJ given as text. `name` is used in messages (e.g. the upload's file name).
Scene LoadObjFromText(const std::string& name, const std::string& obj_text,
                      const MtlReader& read_mtl, const BuildOptions& options);

// Loads an OBJ file; MTL files are looked up beside it.
Scene LoadObjFile(const std::string& path, const BuildOptions& options);

// Loads an uploaded scene file by its name: glTF (.gltf, .glb; gltf_loader.h) or OBJ.
// `read_file` serves the other files it names (MTL libraries, glTF buffers and images).
Scene LoadSceneFromBytes(const std::string& name, const std::string& bytes,
                         const MtlReader& read_file, const BuildOptions& options);

// Loads `builtin:NAME`, a glTF path (.gltf, .glb) or an OBJ path.
Scene LoadScene(const std::string& spec, const BuildOptions& options);

}  // namespace rad
