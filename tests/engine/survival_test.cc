// Survival policies: parsing, the clamp, the (R^2/alpha)_ave figure and its warning.
#include "engine/survival.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

#include "engine/builtin_scenes.h"
#include "engine/error.h"

namespace rad {
namespace {

Scene Furnace() { return MakeBuiltinScene("builtin:furnace", {}); }

void ExpectParseError(const std::string& text, const std::string& part) {
    try {
        PolicySpec::Parse(text);
        FAIL() << "no error for " << text;
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
}

TEST(Survival, ParsesEveryPolicy) {
    EXPECT_EQ(PolicySpec::Parse("reflectance").kind, PolicySpec::Kind::kReflectance);
    PolicySpec c = PolicySpec::Parse("constant:0.25");
    EXPECT_EQ(c.kind, PolicySpec::Kind::kConstant);
    EXPECT_DOUBLE_EQ(c.constant, 0.25);
    PolicySpec i = PolicySpec::Parse("infinite:40");
    EXPECT_EQ(i.kind, PolicySpec::Kind::kInfinite);
    EXPECT_EQ(i.max_length, 40u);
    PolicySpec f = PolicySpec::Parse("file:/tmp/a b.txt");
    EXPECT_EQ(f.kind, PolicySpec::Kind::kFile);
    EXPECT_EQ(f.path, "/tmp/a b.txt");
}

TEST(Survival, RejectsBadPolicies) {
    ExpectParseError("constant:0", "C must be a number in (0, 1]");
    ExpectParseError("constant:1.5", "C must be a number in (0, 1]");
    ExpectParseError("constant:nan", "C must be a number in (0, 1]");
    ExpectParseError("infinite:0", "L must be a whole number");
    ExpectParseError("infinite:2.5", "L must be a whole number");
    ExpectParseError("random", "unknown survival policy 'random'");
    ExpectParseError("reflectance:2", "unknown survival policy");
}

TEST(Survival, ReflectancePolicyUsesTheLargestChannel) {
    Scene s = MakeBuiltinScene("builtin:box", {});
    SurvivalPolicy p = MakeSurvivalPolicy(s, PolicySpec::Parse("reflectance"), true);
    // The floor's R is (0.7, 0.5, 0.3): alpha = 0.7, factors R/alpha = (1, 5/7, 3/7).
    EXPECT_FLOAT_EQ(p.alpha[0], 0.7f);
    EXPECT_FLOAT_EQ(p.weight_factor[0][0], 1.0f);
    EXPECT_FLOAT_EQ(p.weight_factor[0][2], 0.3f / 0.7f);
    EXPECT_EQ(p.clamped_patches, 0u);
}

TEST(Survival, ClampRaisesAlphaAboveRSquared) {
    Scene s = Furnace();
    SurvivalPolicy p = MakeSurvivalPolicy(s, PolicySpec::Parse("constant:0.1"), true);
    EXPECT_FLOAT_EQ(p.alpha[0], 0.25f + kClampEpsilon);
    EXPECT_EQ(p.clamped_patches, 6u);
    SurvivalPolicy u = MakeSurvivalPolicy(s, PolicySpec::Parse("constant:0.1"), false);
    EXPECT_FLOAT_EQ(u.alpha[0], 0.1f);
    EXPECT_EQ(u.clamped_patches, 0u);
}

TEST(Survival, RatioAverageAndWarning) {
    Scene s = Furnace();
    SurvivalPolicy r = MakeSurvivalPolicy(s, PolicySpec::Parse("reflectance"), true);
    EXPECT_NEAR(r.ratio_ave, 0.5, 1e-6);  // R^2/alpha = R
    EXPECT_TRUE(r.Warnings().empty());
    // Unclamped alpha = 0.1 < R^2 = 0.25: the variance does not exist.
    SurvivalPolicy u = MakeSurvivalPolicy(s, PolicySpec::Parse("constant:0.1"), false);
    EXPECT_NEAR(u.ratio_ave, 2.5, 1e-5);
    ASSERT_EQ(u.Warnings().size(), 1u);
    EXPECT_NE(u.Warnings()[0].find("(R^2/alpha)_ave = 2.5 >= 0.9"), std::string::npos);
}

TEST(Survival, InfinitePolicyIsMarkedBiased) {
    SurvivalPolicy p =
        MakeSurvivalPolicy(Furnace(), PolicySpec::Parse("infinite:12"), true);
    EXPECT_TRUE(p.biased());
    EXPECT_FLOAT_EQ(p.alpha[3], 1.0f);
    bool found = false;
    for (const auto& w : p.Warnings()) found |= w.find("biased low") != std::string::npos;
    EXPECT_TRUE(found);
}

TEST(Survival, BlackPatchesEndPaths) {
    // A patch with R = 0 gets alpha = 0 whatever the policy: its weight factor is zero.
    Scene s = MakeBuiltinScene("builtin:cornell", {});
    SurvivalPolicy p = MakeSurvivalPolicy(s, PolicySpec::Parse("constant:0.5"), true);
    for (size_t i = 0; i < s.num_patches(); ++i) {
        if (s.reflectance(i).MaxComponent() == 0)
            EXPECT_EQ(p.alpha[i], 0.0f);
        else
            EXPECT_GT(p.alpha[i], 0.0f);
    }
}

TEST(Survival, FilePolicy) {
    Scene s = Furnace();
    const std::string path = ::testing::TempDir() + "/alpha.txt";
    {
        std::ofstream f(path);
        f << "# one alpha per patch\n0.3 0.4\n0.5\n0.6 0.7 0.8\n";
    }
    SurvivalPolicy p = MakeSurvivalPolicy(s, PolicySpec::Parse("file:" + path), false);
    EXPECT_FLOAT_EQ(p.alpha[0], 0.3f);
    EXPECT_FLOAT_EQ(p.alpha[5], 0.8f);
    {
        std::ofstream f(path);
        f << "0.3 0.4\n";
    }
    try {
        MakeSurvivalPolicy(s, PolicySpec::Parse("file:" + path), true);
        FAIL();
    } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("has 2 values; the scene has 6 patches"),
                  std::string::npos)
            << e.what();
    }
    {
        std::ofstream f(path);
        f << "0.3 0.4 0.5\n0.6 x 0.8\n";
    }
    try {
        MakeSurvivalPolicy(s, PolicySpec::Parse("file:" + path), true);
        FAIL();
    } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find(":2: 'x' is not a finite number"),
                  std::string::npos)
            << e.what();
    }
    {
        std::ofstream f(path);
        f << "0.3 0.4 0.5 0.6 0 0.8\n";
    }
    try {
        MakeSurvivalPolicy(s, PolicySpec::Parse("file:" + path), true);
        FAIL();
    } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("value 0 for patch 4 is not in (0, 1]"),
                  std::string::npos)
            << e.what();
    }
    std::remove(path.c_str());
}

}  // namespace
}  // namespace rad
