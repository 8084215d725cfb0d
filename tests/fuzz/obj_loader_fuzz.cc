// File: tests/fuzz/obj_loader_fuzz.cc
// Fuzzes the OBJ + MTL loader (LoadObjFromText): both files come from one input, split at
// the first line "#mtl" (OBJ before, MTL after); the MTL lookup answers with that MTL text
// for whatever name the OBJ's mtllib asks for, and "not there" when the input has no such
// line. Parsing and validation only: the scene is built, but no BVH (that is the ray
// caster's, which the loader never makes). A bad input must end in rad::Error; anything
// else escaping, or a sanitizer report, is a finding.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "engine/error.h"
#include "engine/obj_loader.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const std::string input(reinterpret_cast<const char*>(data), size);
    static const std::string kSeparator = "\n#mtl\n";
    const size_t cut = input.find(kSeparator);
    const std::string obj = input.substr(0, cut);
    std::optional<std::string> mtl;
    if (cut != std::string::npos) mtl = input.substr(cut + kSeparator.size());
    rad::BuildOptions options;
    // A few hundred patches at most keep each input fast in long runs, where inputs grow
    // towards -max_len; past the limit is an error path too (corpus/obj_loader/
    // too_many_patches, 257 faces in 2.3 KB, reaches it).
    options.max_patches = 256;
    try {
        rad::LoadObjFromText("fuzz.obj", obj,
                             [&](const std::string&) { return mtl; }, options);
    } catch (const rad::Error&) {
    }
    return 0;
}
