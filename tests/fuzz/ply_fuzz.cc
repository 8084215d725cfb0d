// File: tests/fuzz/ply_fuzz.cc
// Fuzzes the PLY reader (ReadPly) on raw bytes: header and binary body alike.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/element_output.h"
#include "engine/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    try {
        rad::ReadPly(std::string_view(reinterpret_cast<const char*>(data), size));
    } catch (const rad::Error&) {
    }
    return 0;
}
