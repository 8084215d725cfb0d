// File: scene_grouping.h
// Over-tessellated input solved at the resolution its lighting needs: neighbouring
// coplanar faces of one material are merged into convex polygons, each one face (the
// whole group when its union is convex, else convex pieces grown face by face). An adaptive solve runs on the grouped scene, so that both its rays (a few
// large triangles instead of thousands) and its elements (refined only where the light
// varies) ignore how finely the input was modelled.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/scene.h"

namespace rad {

struct Grouping {
    Scene scene;                      // one patch per group
    std::vector<uint32_t> patch_group;  // per patch of the input: its patch in `scene`
    size_t merged_faces = 0;          // input patches that joined a larger group
};

// Groups the patches of `scene` (each taken as a face; build it without subdivision).
// Patches are neighbours when they share a vertex position; a group is split into convex
// pieces, each grown from its first patch not yet taken by adding neighbours while the
// union stays convex (its hull's area equal to the pieces' within 1e-6).
Grouping GroupCoplanarPatches(const Scene& scene);

}  // namespace rad
