// File: resource_id.h
// Ids of server-side resources are "PREFIX-N" ("scene-3", "solve-12"). One parser for
// all, so that every RPC turns a malformed id into the same NOT_FOUND.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace rad::service {

// N of "PREFIX-N" (prefix including the dash); 0 when `id` is not of that form.
inline uint64_t ResourceNumber(std::string_view prefix, const std::string& id) {
    if (id.rfind(prefix, 0) != 0 || id.size() == prefix.size() ||
        id.size() > prefix.size() + 19) {
        return 0;
    }
    uint64_t n = 0;
    for (size_t i = prefix.size(); i < id.size(); ++i) {
        if (id[i] < '0' || id[i] > '9') return 0;
        n = n * 10 + uint64_t(id[i] - '0');
    }
    return n;
}

}  // namespace rad::service
