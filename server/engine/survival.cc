#include "engine/survival.h"

#include <algorithm>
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

// The lowest alpha an adaptive policy gives a patch: R^(4/3) + eps keeps R^4/alpha^3 < 1
// patch by patch, which bounds the fourth moment as R^2/alpha < 1 bounds the second, so
// the variance the solve reports stays trustworthy. (With only R^2 + eps, a nearly closed
// room of high R can push rho(diag(R^4/alpha^3) F) past 1, and the sample variance then
// jumps from seed to seed.)
double AdaptiveFloor(double r) {
    return std::min(1.0, std::pow(r, 4.0 / 3.0) + kClampEpsilon);
}

// alpha_i = clamp(c q_i, AdaptiveFloor(R_i), 1), with the one free constant c chosen so
// that the area-average alpha equals the area-average R: survival moves to where q is
// high at the same mean cost per path as alpha = R (plain q / max q starves most of the
// scene).
std::vector<float> ScaleToMeanReflectance(const Scene& scene,
                                          const std::vector<double>& q,
                                          const PolicySpec& spec) {
    const size_t n = scene.num_patches();
    double top = 0, target = 0;
    for (size_t i = 0; i < n; ++i) {
        top = std::max(top, q[i]);
        target += scene.area(i) * double(scene.reflectance(i).MaxComponent());
    }
    target /= scene.total_area();
    if (!(top > 0)) {
        throw Error(ErrorCode::kFailedPrecondition,
                    "policy '" + spec.text + "': the coarse solution is zero everywhere");
    }
    auto alpha = [&](size_t i, double c) {
        const double r = scene.reflectance(i).MaxComponent();
        if (r == 0) return 0.0;
        return std::clamp(c * std::max(0.0, q[i]), AdaptiveFloor(r), 1.0);
    };
    auto mean = [&](double c) {
        double m = 0;
        for (size_t i = 0; i < n; ++i) m += scene.area(i) * alpha(i, c);
        return m / scene.total_area();
    };
    // mean(c) grows with c from mean(0) (everything at the floor) to mean(inf) (all 1).
    double lo = 0, hi = 1 / top;
    while (mean(hi) < target && hi < 1e30 / top) hi *= 2;
    for (int it = 0; it < 100; ++it) {
        double mid = 0.5 * (lo + hi);
        (mean(mid) < target ? lo : hi) = mid;
    }
    std::vector<float> out(n);
    for (size_t i = 0; i < n; ++i) out[i] = float(alpha(i, hi));
    return out;
}

// q_i = largest channel of b_i = B_i - E_i (radiosity-driven) or I_i - V_i
// (importance-driven), as the caller computed it.
std::vector<double> AdaptiveInput(const Scene& scene, const PolicySpec& spec,
                                  const PolicyContext& context) {
    const size_t n = scene.num_patches();
    std::vector<double> q(n);
    if (spec.kind == PolicySpec::Kind::kImportanceDriven) {
        if (!context.importance || context.importance->size() != n) {
            throw Error(
                ErrorCode::kFailedPrecondition,
                "policy '" + spec.text +
                    "' needs the received importance of its region, solved on the "
                    "scene's form factors");
        }
        return *context.importance;
    }
    if (!context.reflected || context.reflected->size() != n) {
        throw Error(
            ErrorCode::kFailedPrecondition,
            "policy '" + spec.text +
                "' needs a coarse solution: give one as radiosity-driven:RESULT.csv, or "
                "switch to it during a solve that already has samples");
    }
    for (size_t i = 0; i < n; ++i) q[i] = (*context.reflected)[i].MaxComponent();
    return q;
}

}  // namespace

std::vector<float> ReadPolicyFile(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw Error(ErrorCode::kNotFound, "policy file " + path + ": cannot open");
    return ReadPolicyText(in, path);
}

std::vector<float> ReadPolicyText(std::istream& in, const std::string& path) {
    std::vector<float> values;
    std::string line;
    for (int number = 1; std::getline(in, line); ++number) {
        if (size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);
        std::istringstream tokens(line);
        std::string token;
        while (tokens >> token) {
            double v;
            if (!ParseDouble(token, &v)) {
                ThrowInvalid("policy file " + path + ":" + std::to_string(number) +
                             ": '" + token + "' is not a finite number");
            }
            values.push_back(float(v));
        }
    }
    return values;
}

PolicySpec PolicySpec::Parse(std::string_view text) {
    PolicySpec spec;
    spec.text = std::string(text);
    size_t colon = text.find(':');
    std::string_view name = text.substr(0, colon);
    std::string_view arg = colon == std::string_view::npos ? "" : text.substr(colon + 1);
    const std::string usage =
        "; expected reflectance, constant:C (0 < C <= 1), infinite:L (L >= 1 rays), "
        "file:PATH, radiosity-driven[:RESULT.csv] or importance-driven:REGION";
    if (name == "reflectance" && colon == std::string_view::npos) {
        spec.kind = Kind::kReflectance;
    } else if (name == "constant") {
        spec.kind = Kind::kConstant;
        if (!ParseDouble(arg, &spec.constant) ||
            !(spec.constant > 0 && spec.constant <= 1)) {
            ThrowInvalid("policy '" + spec.text + "': C must be a number in (0, 1]" +
                         usage);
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
    } else if (name == "radiosity-driven") {
        spec.kind = Kind::kRadiosityDriven;
        spec.path = std::string(arg);
    } else if (name == "importance-driven" && !arg.empty()) {
        spec.kind = Kind::kImportanceDriven;
        spec.region = std::string(arg);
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

SurvivalPolicy MakeSurvivalPolicy(const Scene& scene, const PolicySpec& spec, bool clamp,
                                  const PolicyContext& context) {
    const size_t n = scene.num_patches();
    std::vector<float> raw(n);
    bool adaptive = false;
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
            std::vector<float> values = spec.kind == PolicySpec::Kind::kFile
                                            ? ReadPolicyFile(spec.path)
                                            : spec.values;
            const std::string what = spec.kind == PolicySpec::Kind::kFile
                                         ? "policy file " + spec.path
                                         : std::string("per-patch policy");
            if (values.size() != n) {
                ThrowInvalid(
                    what + ": has " + std::to_string(values.size()) +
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
        case PolicySpec::Kind::kRadiosityDriven:
        case PolicySpec::Kind::kImportanceDriven: {
            const std::vector<double> q = AdaptiveInput(scene, spec, context);
            raw = ScaleToMeanReflectance(scene, q, spec);
            adaptive = true;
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
        } else if (clamp || adaptive) {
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
