// File: solve_flags.h
// The flags of `radiosity solve` (and of `start`, which takes the same) and the one path
// from them to what a solve is asked to do: flags -> rad::SolveOptions (the engine's
// plain options, which the offline solve runs) -> pb::StartSolveRequest (what a remote
// solve sends). Keeping a single mapping is what makes a remote solve play the same paths
// as the local one: a file:PATH policy, for instance, is read once, here, for both.
//
// Counts of paths are parsed by one function (ParseCount) for every option that takes
// one, so that 1e9 and 2.5e6 are accepted wherever 1000000000 is.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "engine/solve_options.h"
#include "engine/survival.h"
#include "engine/walk.h"
#include "radiosity/v1/radiosity.pb.h"

namespace rad::cli {

namespace pb = ::radiosity::v1;

// The flags of `radiosity solve` that the local and the remote solve share.
struct SolveArgs {
    std::string scene;
    std::string estimator = "shooting";
    std::string starts = "uniform";
    std::string policy = "reflectance";
    bool no_clamp = false;
    std::string transition = "discrete";
    std::string sampler = "auto";
    bool light_sampling = false;  // gathering: --light-sampling
    uint64_t paths = 1'000'000;
    bool paths_given = false;  // --paths was on the command line (not the default)
    uint64_t seed = 1;
    int threads = 0;
    double max_edge = 0;
    std::string region;  // gathering starts only here; both estimators report on it
    bool transition_given = false;  // --transition was on the command line
    // Adaptive elements: --adaptive, --max-patches (the leaf budget), --min-element.
    // --max-edge is then the top cells' largest edge.
    bool adaptive = false;
    uint64_t max_patches = 10'000;
    bool max_patches_given = false;
    double min_element = 0;
    std::string csv, png, ply;
    std::string gltf, exr;  // --gltf: the solved mesh (.glb); --exr: the linear picture
    bool flat = false;  // --flat: the PNG flat-shaded (per patch or element)
};

// What `solve` takes beyond the offline flags when it runs on a server (and `start`),
// and the offline solve's checkpoint (`solve` only).
struct RemoteSolveArgs {
    std::string server;        // empty: solve locally
    uint64_t batch_paths = 0;  // 0 = the server's automatic batches
    double time_budget = 0;    // seconds of running time; 0 = none
    double target_error = 0;   // target relative standard error; 0 = none
    bool predict = false;      // StartSolveRequest.predict
    // The offline solve's checkpoint (README.md, "Checkpoints"): resumed from when it
    // exists, written every checkpoint_interval seconds at batch boundaries and at the
    // end; empty = none.
    std::string checkpoint;
    double checkpoint_interval = 5;
    // Under MPI: how the ranks reduce their batches (README.md, "Running on many
    // processes (MPI)"): auto, all (every rank merges every part) or owner (each rank
    // merges its own patches' entries).
    std::string mpi_reduce = "auto";
    // Under MPI: whether the ranks time plain exchanges between the batches for the
    // communication model (README.md, "The model measured inside the solve").
    bool mpi_probe = false;
    std::string tls_ca;        // --tls-ca: PEM of the CA to trust; empty: plaintext
    std::string token_file;    // --token-file / $RADIOSITY_TOKEN_FILE; empty: no token
};

// The largest path budget the command line takes (about a day on a large machine).
inline constexpr uint64_t kMaxPaths = 10'000'000'000'000;
// The largest batch the service plays (radiosity.proto, SolveOptions.batch_paths).
inline constexpr uint64_t kMaxBatchPaths = uint64_t(1) << 32;

// Parses a count as the command line takes it: a whole number, written as an integer
// (1000000) or in floating form when its value is an exact integer (1e6, 2.5e6, 1.0e3).
// Returns nullopt and sets *error (e.g. "2.5 is not a whole number") when `text` is not
// a number, not whole, or outside [min, max].
std::optional<uint64_t> ParseCount(std::string_view text, uint64_t min, uint64_t max,
                                   std::string* error);
// Adds option `name` to `app` for a count bound to *value, parsed by ParseCount. A bad
// value is a CLI::ValidationError "NAME: ..." (exit status 2).
CLI::Option* AddCountOption(CLI::App* app, const std::string& name, uint64_t* value,
                            const std::string& description, uint64_t min, uint64_t max);

// Adds the solve flags (all of `radiosity solve`'s but SCENE; --csv and --png only when
// `with_outputs`) to a subcommand, so that the local and remote solves take the same.
void AddSolveFlags(CLI::App* app, SolveArgs* args, bool with_outputs);
// Adds --tls-ca and --token-file (also $RADIOSITY_TOKEN_FILE) to a command that talks to
// a server.
void AddSecurityOptions(CLI::App* cmd, std::string* tls_ca, std::string* token_file);
// Adds --server and the remote-only solve options to the `solve` subcommand.
void AddRemoteSolveOptions(CLI::App* solve, RemoteSolveArgs* remote);
// Checks the remote-only option (--predict) was not given without --server; throws
// rad::Error.
void CheckLocalSolve(const CLI::App* solve);

// The flag values of --estimator, --starts and --transition (checked by CLI11 already).
rad::Estimator EstimatorFromFlag(const std::string& flag);
rad::Starts StartsFromFlag(const std::string& flag);
rad::Transition TransitionFromFlag(const std::string& flag);
rad::Sampler SamplerFromFlag(const std::string& flag);

// A --policy value as the engine takes it: PolicySpec::Parse, and a file:PATH policy
// read here (rad::ReadPolicyFile) into a kArray spec whose text stays "file:PATH", so
// that the local and the remote solve use the same values. Throws rad::Error.
rad::PolicySpec PolicyFromFlag(const std::string& flag);

// The options of a solve from its flags. `remote` (may be null) adds the stopping rules
// and batch size only a remote solve takes: --paths is the path budget unless only a time
// budget or a target error was given (then there is none).
rad::SolveOptions ToSolveOptions(const SolveArgs& args, const RemoteSolveArgs* remote);

// The proto side of the same options. `threads`: SolveOptions.threads (0 = the server's
// share); `predict`: StartSolveRequest.predict.
pb::StartSolveRequest ToStartRequest(const rad::SolveOptions& options,
                                     const std::string& scene_id, int threads,
                                     bool predict);
// A policy as the service takes it: a kArray (or kFile, read now) spec as a per-patch
// alpha array labelled with its text, any other as its text. `clamp`: !no_clamp.
void ToProto(const rad::PolicySpec& spec, bool clamp, pb::SurvivalPolicy* out);
pb::Estimator ToProto(rad::Estimator estimator);
pb::Starts ToProto(rad::Starts starts);
pb::Transition ToProto(rad::Transition transition);
pb::Sampler ToProto(rad::Sampler sampler);

}  // namespace rad::cli
