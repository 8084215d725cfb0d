// File: tests/fuzz/policy_fuzz.cc
// Fuzzes the survival policy inputs: the first line of the input is a --policy value
// (PolicySpec::Parse), the rest a policy file (ReadPolicyText). Policies that need nothing
// but the scene are then evaluated on a small fixed box (MakeSurvivalPolicy), the file's
// values as a per-patch array, so that the range checks see fuzzed values too.
#include <cstddef>
#include <cstdint>
#include <sstream>
#include <string>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/survival.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    static const rad::Scene scene = rad::MakeBuiltinScene("builtin:box", {});
    const std::string input(reinterpret_cast<const char*>(data), size);
    const size_t newline = input.find('\n');
    const std::string flag = input.substr(0, newline);
    const std::string file = newline == std::string::npos ? "" : input.substr(newline + 1);
    try {
        const rad::PolicySpec spec = rad::PolicySpec::Parse(flag);
        if (spec.kind == rad::PolicySpec::Kind::kReflectance ||
            spec.kind == rad::PolicySpec::Kind::kConstant ||
            spec.kind == rad::PolicySpec::Kind::kInfinite) {
            rad::MakeSurvivalPolicy(scene, spec, /*clamp=*/true);
        }
    } catch (const rad::Error&) {
    }
    try {
        std::istringstream in(file);
        rad::PolicySpec spec;
        spec.kind = rad::PolicySpec::Kind::kArray;
        spec.values = rad::ReadPolicyText(in, "fuzz.txt");
        rad::MakeSurvivalPolicy(scene, spec, /*clamp=*/!spec.values.empty() &&
                                                 spec.values[0] > 0.5f);
    } catch (const rad::Error&) {
    }
    return 0;
}
