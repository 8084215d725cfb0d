// File: patch_result.h
// One patch's estimate as a solve reports it: the radiosity B and the variance of that
// estimate. Its own header because the writers, readers and policies that consume results
// need only this, not the solver that produces them.
#pragma once

#include "engine/vec.h"

namespace rad {

struct PatchResult {
    RgbD radiosity;  // B = E + mean b, W/m^2
    RgbD variance;   // estimated variance of B (of the mean over paths)
};

}  // namespace rad
