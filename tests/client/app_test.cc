// The `radiosity` app built once and parsed many times (client/app.h), as the CLI fuzz
// harness uses it: after Reset(), a parse must end exactly as the same parse of a freshly
// built app, whatever the parse before it bound or failed on. Every option of every
// subcommand is compared through CLI11's own view of its bound value (the string its
// default function makes of it), and the solve's flags, which CLI11 cannot show, through
// SolveArgs and the one mapping to the StartSolve request.
#include "client/app.h"

#include <gtest/gtest.h>

#include <sstream>
#include <string>
#include <vector>

#include "client/solve_flags.h"
#include "engine/error.h"

namespace rad::cli {
namespace {

// Parses `radiosity WORDS...`; false when CLI11 refused it (what main reports, exit 2).
bool Parse(RadiosityApp& cli, std::vector<std::string> words) {
    words.insert(words.begin(), "radiosity");
    std::vector<char*> argv;
    for (std::string& w : words) argv.push_back(w.data());
    try {
        cli.app.parse(int(argv.size()), argv.data());
        return true;
    } catch (const CLI::Error&) {
        return false;
    }
}

// What the app holds after a parse, one line per option: which subcommands were parsed,
// what each option was given, and the value now in the variable it is bound to. Flags
// (which have no such view) show only what they were given.
std::string Describe(CLI::App& app, const std::string& path = "radiosity") {
    std::ostringstream out;
    out << path << " parsed=" << app.count() << "\n";
    for (CLI::Option* opt : app.get_options([](CLI::Option*) { return true; })) {
        // Writes the bound value into the option's default string, which a parse only
        // reads for options forced to run their callback (none here).
        opt->capture_default_str();
        out << path << " " << opt->get_name() << " count=" << opt->count() << " given=";
        for (const std::string& r : opt->results()) out << "[" << r << "]";
        out << " value=[" << opt->get_default_str() << "]\n";
    }
    for (CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; }))
        out << Describe(*sub, path + " " + sub->get_name());
    return out.str();
}

// The solve's bound values that Describe cannot show (its flags) and what they map to.
std::string DescribeSolve(const RadiosityApp& cli) {
    const SolveArgs& s = cli.solve_args;
    std::ostringstream out;
    out << "no_clamp=" << s.no_clamp << " light_sampling=" << s.light_sampling
        << " adaptive=" << s.adaptive << " flat=" << s.flat << " predict=" << cli.remote.predict
        << " paths_given=" << s.paths_given << " transition_given=" << s.transition_given
        << " max_patches_given=" << s.max_patches_given << "\n";
    try {
        const rad::SolveOptions options =
            ToSolveOptions(s, cli.remote.server.empty() ? nullptr : &cli.remote);
        out << ToStartRequest(options, "scene-1", s.threads, cli.remote.predict)
                   .DebugString();
    } catch (const rad::Error& e) {
        out << "error: " << e.what();
    }
    return out.str();
}

// One argv for each subcommand group, every option given a value that is not its
// default, and parses that fail after binding some values.
const std::vector<std::vector<std::string>> kArgvs = {
    {"solve", "builtin:box", "--estimator", "gathering", "--starts", "area", "--policy",
     "constant:0.5", "--no-clamp", "--transition", "continuous", "--sampler", "random",
     "--light-sampling", "--paths", "2e6", "--seed", "7", "--threads", "3", "--max-edge",
     "0.5", "--region", "patches:1", "--csv", "a.csv", "--png", "a.png", "--ply", "a.ply",
     "--gltf", "a.glb", "--exr", "a.exr", "--flat"},
    {"solve", "builtin:cornell", "--server", "localhost:1", "--tls-ca", "ca.pem",
     "--token-file", "token", "--batch-paths", "1000", "--time-budget", "2",
     "--target-error", "0.01", "--predict"},
    {"solve", "builtin:box", "--adaptive", "--max-patches", "500", "--min-element", "0.01",
     "--checkpoint", "c.ckpt", "--checkpoint-interval", "9"},
    {"bench", "builtin:box", "--max-edge", "0.2", "--rays", "20000", "--repetitions", "5"},
    {"compare", "s.obj", "r.csv", "ref.csv", "--max-edge", "0.1", "--region", "faces:1"},
    {"reference", "builtin:box", "--max-edge", "0.3", "--rays-per-patch", "10", "--seed",
     "5", "--csv", "x.csv", "--check"},
    {"predict", "builtin:box", "--max-edge", "0.3", "--estimator", "gathering", "--policy",
     "constant:0.3", "--no-clamp", "--rays-per-patch", "10", "--csv", "p.csv", "--measure",
     "1000"},
    {"chart", "builtin:box", "--max-edge", "0.3", "--seconds", "1", "--method",
     "gathering/reflectance", "--method", "shooting/constant:0.5", "--region", "faces:2",
     "--out", "o", "--name", "n", "--reference-rays", "7"},
    {"charts", "--out", "o", "--seconds", "1", "--adaptive", "--quick"},
    {"upload", "s.obj", "--server", "h:1", "--max-edge", "0.2"},
    {"health", "--server", "h:1", "--timeout", "9"},
    {"start", "scene-1", "--server", "h:1", "--paths", "3e6", "--seed", "4", "--estimator",
     "gathering", "--batch-paths", "100", "--time-budget", "3", "--target-error", "0.1",
     "--paused", "--predict", "--watch"},
    {"refine", "solve-1", "--server", "h:1", "--policy", "constant:0.2", "--no-clamp",
     "--estimator", "gathering", "--starts", "area", "--transition", "continuous",
     "--light-sampling", "on", "--region", "faces:1", "--at-paths", "100", "--paths", "10",
     "--time-budget", "4", "--target-error", "0.2", "--pause"},
    {"watch", "solve-1", "--server", "h:1", "--interval", "2"},
    {"result", "solve-1", "--server", "h:1", "--csv", "r.csv", "--png", "r.png", "--ply",
     "r.ply", "--gltf", "r.glb", "--exr", "r.exr", "--width", "64", "--height", "32"},
    {"view", "solve-1", "--server", "h:1", "--listen", "0.0.0.0:1", "--web-root", "w"},
    // --seed is bound before --threads fails its range check.
    {"solve", "builtin:box", "--seed", "9", "--no-clamp", "--threads", "0"},
    {"reference", "builtin:box", "--seed", "9", "--rays-per-patch", "0"},
    {"solve"},
    {},
};

TEST(RadiosityApp, TheArgvsAreAcceptedOrRefusedAsMeant) {
    // Guards the cases below against an argv that fails for a typo and binds nothing.
    for (size_t i = 0; i < kArgvs.size(); ++i) {
        RadiosityApp fresh;
        EXPECT_EQ(Parse(fresh, kArgvs[i]), i + 4 < kArgvs.size()) << "argv " << i;
    }
}

TEST(RadiosityApp, ResetRestoresEveryDefault) {
    RadiosityApp never_parsed;
    const std::string defaults = Describe(never_parsed.app) + DescribeSolve(never_parsed);
    RadiosityApp reused;
    // All of them one after the other into one app, so that every subcommand's values
    // have been bound before the last Reset.
    for (const std::vector<std::string>& argv : kArgvs) {
        Parse(reused, argv);
        reused.Reset();
    }
    EXPECT_EQ(Describe(reused.app) + DescribeSolve(reused), defaults);
}

TEST(RadiosityApp, AParseAfterResetEndsAsOnAFreshApp) {
    // One app for every pair, as the fuzz harness keeps one for every input.
    RadiosityApp reused;
    for (size_t second = 0; second < kArgvs.size(); ++second) {
        RadiosityApp fresh;
        const bool fresh_ok = Parse(fresh, kArgvs[second]);
        const std::string expected = Describe(fresh.app) + DescribeSolve(fresh);
        for (size_t first = 0; first < kArgvs.size(); ++first) {
            Parse(reused, kArgvs[first]);
            reused.Reset();
            EXPECT_EQ(Parse(reused, kArgvs[second]), fresh_ok);
            EXPECT_EQ(Describe(reused.app) + DescribeSolve(reused), expected)
                << "argv " << first << " then " << second;
            reused.Reset();
        }
    }
}

TEST(RadiosityApp, WithoutResetTheValuesOfTheLastParseStay) {
    // The reason Reset exists: CLI11 clears what it saw before a new parse, not what its
    // callbacks wrote.
    RadiosityApp cli;
    ASSERT_TRUE(Parse(cli, {"solve", "builtin:box", "--seed", "7", "--no-clamp"}));
    ASSERT_TRUE(Parse(cli, {"solve", "builtin:box"}));
    EXPECT_EQ(cli.solve_args.seed, 7u);
    EXPECT_TRUE(cli.solve_args.no_clamp);
    cli.Reset();
    ASSERT_TRUE(Parse(cli, {"solve", "builtin:box"}));
    EXPECT_EQ(cli.solve_args.seed, 1u);
    EXPECT_FALSE(cli.solve_args.no_clamp);
}

}  // namespace
}  // namespace rad::cli
