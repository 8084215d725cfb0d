// File: tests/fuzz/region_fuzz.cc
// Fuzzes region specs (ParseRegion: patches:LIST, faces:LIST, material:NAMES) on the
// built-in Cornell box, and the area of any region that parses.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/region.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    static const rad::Scene scene = rad::MakeBuiltinScene("builtin:cornell", {});
    try {
        const rad::Region region =
            rad::ParseRegion(scene, std::string_view(reinterpret_cast<const char*>(data), size));
        region.Area(scene);
    } catch (const rad::Error&) {
    }
    return 0;
}
