// File: tests/fuzz/gltf_fuzz.cc
// Fuzzes the glTF 2.0 loader (LoadGltfFromBytes) on both of its inputs: JSON text
// (.gltf) and binary glTF (.glb), which the loader tells apart by the GLB magic, so one
// harness sees both. External files never come from the disk: the input is split at the
// first line "#file" (the glTF before it, after it the bytes served for whatever uri the
// glTF names, as an external buffer or image), and an input without that line has no
// external files ("not found"). A bad input must end in rad::Error; anything else
// escaping, or a sanitizer report, is a finding.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "engine/error.h"
#include "engine/gltf_loader.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const std::string input(reinterpret_cast<const char*>(data), size);
    static const std::string kSeparator = "\n#file\n";
    const size_t cut = input.find(kSeparator);
    const std::string gltf = input.substr(0, cut);
    std::optional<std::string> file;
    if (cut != std::string::npos) file = input.substr(cut + kSeparator.size());
    rad::BuildOptions options;
    // As the OBJ harness: a few hundred patches keep each input fast, and the limit's
    // error path is in reach of a small input.
    options.max_patches = 256;
    try {
        rad::LoadGltfFromBytes("fuzz.gltf", gltf, [&](const std::string&) { return file; },
                               options);
    } catch (const rad::Error&) {
    }
    return 0;
}
