// File: survival.h
// Survival ("not absorption") probabilities alpha_i, one scalar per patch (README.md,
// "The method"). After arriving at patch i a path goes on with probability alpha_i and
// its weight is multiplied by R_i / alpha_i per channel.
//
// The scalar R used wherever a policy needs one (alpha = R, the clamp, R^2/alpha) is the
// largest of the three channels. With alpha >= max R the per-channel weight factor
// R_c/alpha never exceeds 1, so no channel's weight can grow along a path, and R^2/alpha
// for the worst channel is the one that decides whether the variance exists.
#pragma once

#include <cstdint>
#include <istream>
#include <string>
#include <string_view>
#include <vector>

#include "engine/scene.h"

namespace rad {

struct PolicySpec {
    enum class Kind {
        kReflectance,
        kConstant,
        kInfinite,
        kFile,
        kArray,
        kRadiosityDriven,   // alpha proportional to b from a coarse solution (gathering)
        kImportanceDriven,  // alpha proportional to received importance (shooting)
    };
    Kind kind = Kind::kReflectance;
    double constant = 0;        // kConstant
    uint32_t max_length = 0;    // kInfinite: rays per path at most
    std::string path;           // kFile; kRadiosityDriven: a result CSV (or empty)
    std::string region;         // kImportanceDriven: the region of interest
    std::vector<float> values;  // kArray (and kFile once read): one alpha per patch
    std::string text;           // as the user wrote it, for messages

    // Parses reflectance | constant:C | infinite:L | file:PATH | radiosity-driven[:CSV] |
    // importance-driven:REGION; throws rad::Error.
    static PolicySpec Parse(std::string_view text);
    // Whether the policy needs the received importance to be evaluated (PolicyContext).
    bool needs_importance() const { return kind == Kind::kImportanceDriven; }
    // Whether it needs a coarse solution when no file is given.
    bool needs_estimate() const { return kind == Kind::kRadiosityDriven && path.empty(); }
};

// What the adaptive policies are computed from, computed by the caller (a result file
// read, a linear solve: see ProgressiveSolve and SceneAnalysis), so that evaluating a
// policy here is O(patches) and reads nothing.
struct PolicyContext {
    // b = B - E per patch from a coarse solution (radiosity-driven): the running estimate
    // or a result CSV.
    const std::vector<RgbD>* reflected = nullptr;
    // The received importance I - V per patch (importance-driven: I = V + diag(R) F I,
    // V = 1 on the region; SceneAnalysis::ReceivedImportance).
    const std::vector<double>* importance = nullptr;
};

// The clamp's epsilon: alpha_i >= R_i^2 + kClampEpsilon keeps the variance finite.
inline constexpr float kClampEpsilon = 1e-3f;
// (R^2/alpha)_ave at or above this draws a warning (the paper: keep it below 0.8-0.9).
inline constexpr double kRatioWarning = 0.9;

struct SurvivalPolicy {
    std::string description;         // e.g. "constant:0.3, clamped"
    std::vector<float> alpha;        // per patch, in [0, 1]; 0 only where R = 0
    std::vector<Rgb> weight_factor;  // per patch, R_i / alpha_i (0 where alpha_i = 0)
    uint32_t max_length = 0;         // rays per path at most; 0 = no cap
    bool clamp = true;
    size_t clamped_patches = 0;  // patches the clamp raised
    double ratio_ave = 0;        // (R^2/alpha)_ave, area-weighted, R = max channel

    // A length cap cuts off part of the Neumann series, so the estimate is biased low.
    bool biased() const { return max_length > 0; }
    // Warnings a user must see before trusting the run (empty when none).
    std::vector<std::string> Warnings() const;
};

// Reads a policy file: one survival probability per patch, in patch order, separated by
// whitespace or newlines, `#` starting a comment. Throws rad::Error naming the line of a
// value that is not a number (range checks are MakeSurvivalPolicy's).
std::vector<float> ReadPolicyFile(const std::string& path);
// The same from a stream; `path` stands for the file in messages.
std::vector<float> ReadPolicyText(std::istream& in, const std::string& path);

// Evaluates `spec` on `scene`. A patch with R = 0 always gets alpha = 0: its weight
// factor is zero, so ending the path there changes no score. Throws rad::Error for values
// outside (0, 1], a file that does not hold one value per patch, and the like.
//
// The adaptive policies (radiosity-driven, importance-driven) set alpha_i proportional to
// q_i, the coarse reflected radiosity or the received importance I - V (largest channel),
// kept in [R_i^(4/3) + eps, 1] whatever `clamp` (so that both the variance and its
// estimate exist), with the constant of proportionality chosen so that the area-average
// alpha equals that of alpha = R (the same mean cost per path).
SurvivalPolicy MakeSurvivalPolicy(const Scene& scene, const PolicySpec& spec, bool clamp,
                                  const PolicyContext& context = {});

}  // namespace rad
