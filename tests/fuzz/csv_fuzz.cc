// File: tests/fuzz/csv_fuzz.cc
// Fuzzes the result CSV reader (ReadCsv, what ReadCsvFile and ReadReflectedCsv parse with)
// against a small fixed box, so that a well-formed input can also pass the patch count.
#include <cstddef>
#include <cstdint>
#include <sstream>
#include <string>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/output.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    static const rad::Scene scene = rad::MakeBuiltinScene("builtin:box", {});
    std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
    try {
        rad::ReadCsv(in, "fuzz.csv", scene);
    } catch (const rad::Error&) {
    }
    return 0;
}
