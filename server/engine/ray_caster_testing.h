// File: ray_caster_testing.h
// Test-only hooks into the Embree ray caster (embree_ray_caster.cc), so that tests can
// check that a caster gives back every Embree handle it took, also when its build fails:
// a count of the Embree handles alive in the process, and a cap on the memory Embree may
// allocate, which makes a build fail the way it does when memory runs out. Nothing in
// the engine, the server or the client uses them.
#pragma once

#include <cstdint>

namespace rad::detail {

// Embree devices, scenes and geometries held now by all ray casters of the process.
int LiveEmbreeHandles();

// Ray casters built after this call may allocate at most `bytes` through Embree; past
// that Embree's memory monitor refuses the allocation, the build fails with
// RTC_ERROR_OUT_OF_MEMORY and MakeEmbreeRayCaster throws kInternal. Negative: no cap
// (the default).
void SetEmbreeMemoryCapForTesting(int64_t bytes);

}  // namespace rad::detail
