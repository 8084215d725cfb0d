// File: chart_util.h
// What the chart commands share to write their files: a number formatted for a table or
// a gnuplot script, and gnuplot run on a script the chart has written (it draws the
// PNGs from the CSV and .dat files beside it).
#pragma once

#include <filesystem>
#include <string>

namespace rad::cli {

// `v` through printf format `f` (one conversion of a double), e.g. Fmt("%.3g", v).
std::string Fmt(const char* f, double v);
// Runs gnuplot on `script`; throws rad::Error (kFailedPrecondition) naming the script
// when it fails (the data files are written by then).
void RunGnuplot(const std::filesystem::path& script);

}  // namespace rad::cli
