// File: remote_client.h
// The client side of the radiosity.v1 API, for the `radiosity` command's remote
// subcommands, the service tests and the service benchmark: a blocking wrapper over the
// generated stub that uploads scenes with their MTL files, reassembles streamed snapshots
// from their parts and writes exported files. Failed calls throw RemoteError with the
// server's status.
#pragma once

#include <grpcpp/grpcpp.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/solver.h"
#include "radiosity/v1/radiosity.grpc.pb.h"

namespace rad::cli {

namespace pb = ::radiosity::v1;

class RemoteError : public std::runtime_error {
  public:
    explicit RemoteError(const grpc::Status& status)
        : std::runtime_error(status.error_message()), code_(status.error_code()) {}
    grpc::StatusCode code() const { return code_; }

  private:
    grpc::StatusCode code_;
};

// How a client proves who it is and whom it talks to: with a CA file the channel speaks
// TLS and trusts only servers whose certificate that CA signed; with a token every call
// carries "authorization: Bearer TOKEN" (radiosity-server --auth-token-file).
struct ChannelSecurity {
    std::string tls_ca_file;  // PEM; empty: plaintext
    std::string token;        // empty: none
    // The name the server's certificate must carry, when it is not the address's host
    // (GRPC_SSL_TARGET_NAME_OVERRIDE_ARG); empty: the host.
    std::string tls_server_name;
};

// The security of the channel the flags ask for: reads the token file if one is named.
ChannelSecurity SecurityFromFlags(const std::string& tls_ca,
                                  const std::string& token_file);

// Reads --token-file / $RADIOSITY_TOKEN_FILE (trailing whitespace dropped); throws
// rad::Error (kInvalidArgument) naming the file when it cannot.
std::string ReadTokenFile(const std::string& path);

// A channel to HOST:PORT that accepts messages up to 64 MiB (the API keeps its messages
// under 4 MiB; the margin is for a server configured with larger parts).
std::shared_ptr<grpc::Channel> MakeChannel(const std::string& server,
                                           const ChannelSecurity& security = {});

// One snapshot of a solve as a watcher sees it, its parts put together.
struct RemoteSnapshot {
    pb::SolveUpdate head;  // part 0, without its per-patch arrays
    bool has_patches = false;
    // Per selected patch, in selection order: its scene index and B, variance (RGB).
    std::vector<uint32_t> patches;
    std::vector<double> radiosity, variance;  // 3 per patch
    // Paths each patch's estimate is over, one per patch (empty from a server that does
    // not send them, and for an adaptive solve).
    std::vector<uint64_t> paths;
    // Adaptive solves: every element the stream has sent so far, in id order (the whole
    // mesh at this snapshot; shared with earlier snapshots until the mesh grows), and,
    // when has_leaf_values, the current leaves' ids with their B and variance (RGB).
    std::shared_ptr<const std::vector<pb::Element>> elements;
    bool has_leaf_values = false;
    std::vector<uint32_t> leaf_ids;
    std::vector<double> leaf_radiosity, leaf_variance;  // 3 per leaf
};

// Puts the parts of streamed snapshots together, and an adaptive solve's mesh from the
// elements each snapshot adds; throws RemoteError (DATA_LOSS) on a stream that breaks
// the part protocol or sends elements out of order.
class SnapshotAssembler {
  public:
    // Returns true when `update` completed a snapshot; it is then in snapshot().
    bool Add(const pb::SolveUpdate& update);
    const RemoteSnapshot& snapshot() const { return done_; }

  private:
    RemoteSnapshot building_, done_;
    uint32_t next_part_ = 0;
    std::shared_ptr<const std::vector<pb::Element>> mesh_;  // as of the last snapshot
    std::shared_ptr<std::vector<pb::Element>> grown_;       // this snapshot's, if it adds
};

class RemoteClient {
  public:
    explicit RemoteClient(const std::string& server,
                          const ChannelSecurity& security = {});
    explicit RemoteClient(std::shared_ptr<grpc::Channel> channel);

    // Uploads an OBJ file and the MTL files its mtllib statements name (looked up beside
    // it), in chunks of `chunk_bytes`.
    pb::SceneInfo UploadObj(const std::string& path, double max_edge,
                            size_t chunk_bytes = 1 << 20);
    // Uploads OBJ text and MTL texts given in memory (tests).
    pb::SceneInfo UploadText(const std::string& obj_name, const std::string& obj_text,
                             const std::vector<std::pair<std::string, std::string>>& mtls,
                             double max_edge, size_t chunk_bytes = 1 << 20);
    pb::SceneInfo LoadBuiltin(const std::string& spec, double max_edge);
    // builtin:NAME or an OBJ path.
    pb::SceneInfo LoadScene(const std::string& spec, double max_edge);
    pb::SceneInfo GetScene(const std::string& id);
    std::vector<pb::SceneInfo> ListScenes();
    void DeleteScene(const std::string& id);

    pb::SolveStatus StartSolve(const pb::StartSolveRequest& request);
    pb::SolveStatus GetSolve(const std::string& id);
    std::vector<pb::SolveStatus> ListSolves();
    pb::SolveStatus UpdateSolve(const pb::UpdateSolveRequest& request);
    pb::SolveStatus CancelSolve(const std::string& id);
    void DeleteSolve(const std::string& id);

    // How Watch reads a solve's stream. kCredit: WatchSolveWithCredit, acknowledging each
    // snapshot once `on_snapshot` has returned, so that a client that takes its time
    // next gets the newest state, not a backlog (`credit` snapshots in flight at most;
    // 0 = the server's default). kPlain: WatchSolve, whose in-flight data only the
    // transport bounds (for comparison; kCredit falls back to it on a server that
    // answers UNIMPLEMENTED).
    enum class WatchFlow { kCredit, kPlain };
    // Watches a solve; `on_snapshot` gets every complete snapshot and returns false to
    // stop watching early. Returns the last snapshot seen.
    RemoteSnapshot Watch(const pb::WatchSolveRequest& request,
                         const std::function<bool(const RemoteSnapshot&)>& on_snapshot,
                         WatchFlow flow = WatchFlow::kCredit, int credit = 0);
    // The current estimate of every patch, with the snapshot's progress in *head.
    std::vector<rad::PatchResult> GetResult(const std::string& id,
                                            pb::SolveUpdate* head = nullptr);
    // An exported file's bytes.
    std::string Export(const std::string& id, pb::ExportFormat format, int width = 0,
                       int height = 0);

    // grpc.health.v1 Check of the whole server ("") or of one service: true when
    // SERVING.
    bool Healthy(double timeout_seconds, std::string* status_text,
                 const std::string& service = "");

    pb::RadiosityService::Stub& stub() { return *stub_; }
    const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }

  private:
    std::shared_ptr<grpc::Channel> channel_;
    std::unique_ptr<pb::RadiosityService::Stub> stub_;
};

}  // namespace rad::cli
