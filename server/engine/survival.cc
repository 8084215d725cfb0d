#include "engine/survival.h"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "engine/error.h"

namespace rad {
namespace {

bool ParseDouble(std::string_view s, double* v) {
    auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), *v);
    return ec == std::errc() && ptr == s.data() + s.size() && std::isfinite(*v);
}

std::vector<float> ReadAlphaFile(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw Error(ErrorCode::kNotFound, "policy file " + path + ": cannot open");
    std::vector<float> values;
    std::string line;
    for (int number = 1; std::getline(in, line); ++number) {
        if (size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);
        std::istringstream tokens(line);
        std::string token;
        while (tokens >> token) {
            double v;
            if (!ParseDouble(token, &v)) {
                ThrowInvalid("policy file " + path + ":" + std::to_string(number) + ": '" +
                             token + "' is not a finite number");
            }
            values.push_back(float(v));
        }
    }
    return values;
}

}  // namespace

PolicySpec PolicySpec::Parse(std::string_view text) {
    PolicySpec spec;
    spec.text = std::string(text);
    size_t colon = text.find(':');
    std::string_view name = text.substr(0, colon);
    std::string_view arg = colon == std::string_view::npos ? "" : text.substr(colon + 1);
    const std::string usage =
        "; expected reflectance, constant:C (0 < C <= 1), infinite:L (L >= 1 rays) or "
        "file:PATH";
    if (name == "reflectance" && colon == std::string_view::npos) {
        spec.kind = Kind::kReflectance;
    } else if (name == "constant") {
        spec.kind = Kind::kConstant;
        if (!ParseDouble(arg, &spec.constant) || !(spec.constant > 0 && spec.constant <= 1)) {
            ThrowInvalid("policy '" + spec.text + "': C must be a number in (0, 1]" + usage);
        }
    } else if (name == "infinite") {
        spec.kind = Kind::kInfinite;
        double l;
        if (!ParseDouble(arg, &l) || l < 1 || l > 1e7 || l != std::floor(l)) {
            ThrowInvalid("policy '" + spec.text +
                         "': L must be a whole number of rays in [1, 1e7]" + usage);
        }
        spec.max_length = uint32_t(l);
    } else if (name == "file" && !arg.empty()) {
        spec.kind = Kind::kFile;
        spec.path = std::string(arg);
    } else {
        ThrowInvalid("unknown survival policy '" + spec.text + "'" + usage);
    }
    return spec;
}

std::vector<std::string> SurvivalPolicy::Warnings() const {
    std::vector<std::string> w;
    if (ratio_ave >= kRatioWarning) {
        std::ostringstream s;
        s << "survival policy " << description << ": (R^2/alpha)_ave = " << ratio_ave
          << " >= " << kRatioWarning
          << "; the variance may be huge or infinite (it is finite only if the spectral "
             "radius of diag(R^2/alpha) F is below 1)";
        w.push_back(s.str());
    }
    if (biased()) {
        w.push_back("survival policy " + description + ": paths are cut after " +
                    std::to_string(max_length) +
                    " rays, so the estimate is biased low (the infinite-path estimator "
                    "needs a cap)");
    }
    return w;
}

SurvivalPolicy MakeSurvivalPolicy(const Scene& scene, const PolicySpec& spec, bool clamp) {
    const size_t n = scene.num_patches();
    std::vector<float> raw(n);
    switch (spec.kind) {
        case PolicySpec::Kind::kReflectance:
            for (size_t i = 0; i < n; ++i) raw[i] = scene.reflectance(i).MaxComponent();
            break;
        case PolicySpec::Kind::kConstant:
            std::fill(raw.begin(), raw.end(), float(spec.constant));
            break;
        case PolicySpec::Kind::kInfinite:
            std::fill(raw.begin(), raw.end(), 1.0f);
            break;
        case PolicySpec::Kind::kFile:
        case PolicySpec::Kind::kArray: {
            std::vector<float> values =
                spec.kind == PolicySpec::Kind::kFile ? ReadAlphaFile(spec.path) : spec.values;
            const std::string what = spec.kind == PolicySpec::Kind::kFile
                                         ? "policy file " + spec.path
                                         : std::string("per-patch policy");
            if (values.size() != n) {
                ThrowInvalid(what + ": has " + std::to_string(values.size()) +
                             " values; the scene has " + std::to_string(n) +
                             " patches (one survival probability per patch, in patch order)");
            }
            for (size_t i = 0; i < n; ++i) {
                if (!(values[i] > 0 && values[i] <= 1)) {
                    std::ostringstream s;
                    s << what << ": value " << values[i] << " for patch " << i
                      << " is not in (0, 1]";
                    ThrowInvalid(s.str());
                }
            }
            raw = std::move(values);
            break;
        }
    }

    SurvivalPolicy p;
    p.description = spec.text.empty() ? "reflectance" : spec.text;
    p.clamp = clamp;
    p.max_length = spec.max_length;
    p.alpha.resize(n);
    p.weight_factor.resize(n);
    double ratio_area = 0;
    for (size_t i = 0; i < n; ++i) {
        const Rgb r = scene.reflectance(i);
        const float rmax = r.MaxComponent();
        float a = raw[i];
        if (rmax == 0) {
            a = 0;
        } else if (clamp) {
            float floor = std::min(1.0f, rmax * rmax + kClampEpsilon);
            if (a < floor) {
                a = floor;
                ++p.clamped_patches;
            }
            a = std::min(a, 1.0f);
        }
        p.alpha[i] = a;
        p.weight_factor[i] = a > 0 ? Rgb(r[0] / a, r[1] / a, r[2] / a) : Rgb(0);
        if (a > 0) ratio_area += double(scene.area(i)) * rmax * rmax / a;
    }
    p.ratio_ave = ratio_area / scene.total_area();
    if (!clamp) p.description += ", unclamped";
    return p;
}

}  // namespace rad
