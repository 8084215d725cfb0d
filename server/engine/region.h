// File: region.h
// A region of interest: the patches a user cares about. Gathering can start paths from
// them alone, importance-driven survival steers shooting paths towards them, and errors
// can be reported on them only. Written as
//   patches:LIST    patch indices, e.g. patches:0-99,120
//   faces:LIST      every patch of these source faces (0-based, input order)
//   material:NAMES  every patch of these materials, e.g. material:red+green
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "engine/scene.h"

namespace rad {

struct Region {
    std::string text;
    std::vector<uint32_t> patches;  // sorted, unique
    bool empty() const { return patches.empty(); }
    double Area(const Scene& scene) const;
};

// Throws rad::Error for bad syntax, indices out of range, unknown materials or an empty
// result.
Region ParseRegion(const Scene& scene, std::string_view text);

}  // namespace rad
