// File: tests/soak/server_process.h
// The radiosity-server process a soak run drives: started on a free loopback port (its
// "listening on HOST:PORT" line read from a pipe), polled for a crash, its memory read
// from /proc, and stopped with SIGTERM at the end, as an operator would stop it.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

namespace rad::soak {

// Resident and peak resident memory of a process (VmRSS, VmHWM), bytes.
struct Memory {
    size_t rss = 0;
    size_t peak = 0;
};
// Memory of process `pid`, or nothing once it has gone.
std::optional<Memory> ReadMemory(pid_t pid);

class ServerProcess {
  public:
    // Starts `binary --listen 127.0.0.1:0 args...` with its stderr appended to
    // `log_path` and waits up to `start_seconds` for its listening line; throws
    // std::runtime_error saying why when it does not come. The server is killed when
    // this process dies (PR_SET_PDEATHSIG), so a failed soak leaves none behind.
    ServerProcess(const std::string& binary, const std::vector<std::string>& args,
                  const std::string& log_path, double start_seconds);
    ~ServerProcess();
    ServerProcess(const ServerProcess&) = delete;
    ServerProcess& operator=(const ServerProcess&) = delete;

    const std::string& address() const { return address_; }
    // Where its metrics are served, when `args` hold --metrics-listen (its second line,
    // "metrics on HOST:PORT"); empty otherwise.
    const std::string& metrics_address() const { return metrics_address_; }
    pid_t pid() const { return pid_; }

    // Whether it still runs; once it has exited, `how` says how ("exit status 0",
    // "killed by signal 11"). One thread at a time.
    bool Running(std::string* how);
    // SIGTERM, then up to `timeout` seconds for it to exit (SIGKILL after). Returns
    // whether it exited with status 0; `how` and `seconds` say how and how soon.
    bool Stop(double timeout, std::string* how, double* seconds);

  private:
    pid_t pid_ = -1;
    int stdout_fd_ = -1;  // kept open, so that the server never writes into a closed pipe
    std::string address_;
    std::string metrics_address_;
    bool exited_ = false;
    int status_ = 0;
};

}  // namespace rad::soak
