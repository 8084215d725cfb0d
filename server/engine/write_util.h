// File: write_util.h
// The two ways the engine's writers put a number down, shared by output.cc and
// element_output.cc: as text in the shortest form that reads back to the same double
// (CSV), and as the value's bytes in memory order (binary little-endian PLY; the PLY
// writers check the machine's byte order).
#pragma once

#include <charconv>
#include <cstring>
#include <ostream>
#include <string>

namespace rad::write_util {

inline void PutShortest(std::ostream& out, double v) {
    char buf[32];
    auto [end, ec] = std::to_chars(buf, buf + sizeof(buf), v);
    out.write(buf, end - buf);
}

template <typename T>
void AppendBytes(std::string* out, T value) {
    char bytes[sizeof(T)];
    std::memcpy(bytes, &value, sizeof(T));
    out->append(bytes, sizeof(T));
}

}  // namespace rad::write_util
