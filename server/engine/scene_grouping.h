// File: scene_grouping.h
// Over-tessellated input solved at the resolution its lighting needs: neighbouring
// coplanar faces of one material are merged into convex polygons, each one face (the
// whole group when its union is convex, else a few convex pieces). An adaptive solve
// runs on the grouped scene, so that both its rays (a few large triangles instead of
// thousands) and its elements (refined only where the light varies) ignore how finely
// the input was modelled.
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
// Patches are neighbours when they share a vertex position; neighbours of one material
// whose planes are within 0.8 degrees join a group, as long as the group's corners stay
// within 1/200 of its size off its plane (else it is grouped again by exact planes, so
// that a tessellated curve is not flattened). A group's pieces keep the input's corners,
// so a slightly warped face split up comes back as it was. A group whose union is not
// convex is split into convex pieces two ways, and the one with fewer pieces is kept:
// pieces grown from the patches (each neighbour added while the union stays convex, its
// hull's area equal to the pieces' within 1e-6), and the union's boundary cut afresh
// (triangles merged while convex). A patch then belongs to the cut piece that holds the
// mean of its corners, which `patch_group` says. Only a boundary of clean loops is cut
// afresh: one that a T-junction, an overlap or a corner touching itself spoils keeps the
// grown pieces. Where a solid stands on a group, its feet (a closed loop of other faces'
// edges in the group's plane, those faces in front of it, strictly inside it) are cut out
// of the union first, and what they enclose is a piece of its own: the light reaches the
// group up to the feet and not inside, so the pieces' edges follow that jump (README.md,
// "Where a solid stands on a surface").
Grouping GroupCoplanarPatches(const Scene& scene);

}  // namespace rad
