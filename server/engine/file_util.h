// File: file_util.h
// Reading a whole file into memory, the one way the loaders (OBJ and its MTL files, glTF
// and its external buffers and images) and the client's upload do it. "Not there or not
// readable" is an empty optional, not an error, because each caller words that error
// itself (a missing MTL is a warning, a missing scene names the flag that gave it).
#pragma once

#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>

namespace rad {

inline std::optional<std::string> ReadWholeFile(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) return std::nullopt;
    std::ostringstream s;
    s << in.rdbuf();
    if (in.bad()) return std::nullopt;
    return std::move(s).str();
}

}  // namespace rad
