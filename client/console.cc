#include "client/console.h"

#include <cstdio>
#include <iostream>

#include "engine/obj_loader.h"

namespace rad::cli {

std::string Human(double v) {
    char buf[32];
    if (v >= 1e9)
        std::snprintf(buf, sizeof buf, "%.2fG", v / 1e9);
    else if (v >= 1e6)
        std::snprintf(buf, sizeof buf, "%.2fM", v / 1e6);
    else if (v >= 1e3)
        std::snprintf(buf, sizeof buf, "%.1fk", v / 1e3);
    else
        std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
}

void Warn(const std::string& message) {
    std::cerr << "radiosity: warning: " << message << "\n";
}

rad::Scene LoadWithWarnings(const std::string& spec, double max_edge) {
    rad::BuildOptions build;
    build.max_edge = max_edge;
    rad::Scene scene = rad::LoadScene(spec, build);
    for (const auto& w : scene.warnings()) Warn(scene.name() + ": " + w);
    return scene;
}

}  // namespace rad::cli
