// File: builtin_scenes.h
// Scenes that need no files, selected as `builtin:NAME[:key=value,...]`:
//   cornell  the Cornell box from the published Cornell University measurements (in
//   metres;
//            open at the front, z = 0, as the real box is), white/red/green/light
//            materials, diffuse white blocks, and the published camera. Key light=S (0 <
//            S <= 1) shrinks the light's side by S at the same power. Key split=K (a
//            whole number, 1 to 256) models it over-tessellated: every face becomes the
//            2 K^2 triangles of its fan, each fan triangle split into K^2 similar ones,
//            as separate input faces on the same surfaces (split=16: 9,728 triangles),
//            for measuring how a solve copes with input finer than its lighting.
//   furnace  a closed unit cube, every patch R = 0.5 (key r) and E = 1, so B = 1/(1-R).
//   box      an empty axis-aligned box [0,w]x[0,h]x[0,d] of six one-sided rectangles
//   facing
//            inwards, in the order floor, ceiling, back (z=0), front (z=d), left (x=0),
//            right (x=w). Keys: w, h, d (sizes, default 1), open=1 (no front face, so
//            rays escape through it). The ceiling is the light.
//   rooms    two 2x2x2 rooms side by side joined by a square window (key window, default
//            0.4), a light under each ceiling; room a has R = ra (0.9), room b and its
//            far wall (material far_wall, x = 4) R = rb (0.6). A region of interest in
//            room b makes room a a region where shooting paths are wasted.
#pragma once

#include <string>
#include <string_view>

#include "engine/scene.h"

namespace rad {

// True when `spec` names a built-in scene (starts with "builtin:").
bool IsBuiltinSpec(std::string_view spec);

// Builds the named built-in scene; throws rad::Error naming the bad part of the spec.
Scene MakeBuiltinScene(std::string_view spec, const BuildOptions& options);

}  // namespace rad
