// File: console.h
// What every `radiosity` subcommand uses to talk to people: numbers in short form, one
// warning a line on stderr, and a scene loaded with its loader's warnings shown.
#pragma once

#include <chrono>
#include <string>

#include "engine/scene.h"

namespace rad::cli {

std::string Human(double v);  // 1234567 -> "1.23M"
// Seconds on the steady clock since t0.
inline double Seconds(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
// "radiosity: warning: MESSAGE" on stderr.
void Warn(const std::string& message);
// Loads SPEC (an .obj file or builtin:NAME), subdivided to `max_edge` (0 = as is), and
// warns about whatever the loader let through; throws rad::Error.
rad::Scene LoadWithWarnings(const std::string& spec, double max_edge);

}  // namespace rad::cli
