#include "client/chart_util.h"

#include <cstdio>
#include <cstdlib>

#include "engine/error.h"

namespace rad::cli {

std::string Fmt(const char* f, double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, f, v);
    return buf;
}

void RunGnuplot(const std::filesystem::path& script) {
    std::string cmd = "gnuplot '" + script.string() + "'";
    int rc = std::system(cmd.c_str());
    if (rc != 0) {
        throw Error(ErrorCode::kFailedPrecondition,
                    "gnuplot failed on " + script.string() +
                        " (install gnuplot-nox; the CSV files are written)");
    }
}

}  // namespace rad::cli
