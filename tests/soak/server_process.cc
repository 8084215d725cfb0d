#include "server_process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <thread>

namespace rad::soak {
namespace {

using Clock = std::chrono::steady_clock;

std::string Describe(int status) {
    if (WIFEXITED(status)) return "exit status " + std::to_string(WEXITSTATUS(status));
    if (WIFSIGNALED(status))
        return "killed by signal " + std::to_string(WTERMSIG(status));
    return "status " + std::to_string(status);
}

}  // namespace

std::optional<Memory> ReadMemory(pid_t pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    if (!in) return std::nullopt;
    Memory m;
    std::string line;
    bool found = false;
    // The values are in kB ("VmRSS:\t  123456 kB").
    auto value = [&](const char* key, size_t* out) {
        if (line.rfind(key, 0) != 0) return;
        *out = size_t(std::stoull(line.substr(std::strlen(key)))) * 1024;
        found = true;
    };
    while (std::getline(in, line)) {
        value("VmRSS:", &m.rss);
        value("VmHWM:", &m.peak);
    }
    // A zombie has a status file without memory lines.
    if (!found) return std::nullopt;
    return m;
}

ServerProcess::ServerProcess(const std::string& binary,
                             const std::vector<std::string>& args,
                             const std::string& log_path, double start_seconds) {
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe: " + std::string(strerror(errno)));
    const int log =
        open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (log < 0) {
        close(out[0]);
        close(out[1]);
        throw std::runtime_error(log_path +
                                 ": cannot open the server log: " + strerror(errno));
    }
    std::vector<std::string> argv_text = {binary, "--listen", "127.0.0.1:0"};
    argv_text.insert(argv_text.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : argv_text) argv.push_back(a.data());
    argv.push_back(nullptr);
    const pid_t parent = getpid();
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork: " + std::string(strerror(errno)));
    if (pid_ == 0) {
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        if (getppid() != parent) _exit(127);
        dup2(out[1], 1);
        dup2(log, 2);
        close(out[0]);
        close(out[1]);
        execv(binary.c_str(), argv.data());
        const std::string why = binary + ": cannot run: " + strerror(errno) + "\n";
        (void)!write(2, why.data(), why.size());
        _exit(127);
    }
    close(out[1]);
    close(log);
    stdout_fd_ = out[0];

    // Read the listening line (and, with --metrics-listen, the metrics line after it),
    // with a deadline.
    const bool metrics =
        std::find(args.begin(), args.end(), "--metrics-listen") != args.end();
    const size_t lines = metrics ? 2 : 1;
    const auto deadline = Clock::now() + std::chrono::duration<double>(start_seconds);
    std::string text;
    while (size_t(std::count(text.begin(), text.end(), '\n')) < lines) {
        const auto left =
            std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now())
                .count();
        pollfd p{stdout_fd_, POLLIN, 0};
        if (left <= 0 || poll(&p, 1, int(left)) <= 0) {
            throw std::runtime_error(binary + " printed no listening line within " +
                                     std::to_string(int(start_seconds)) + " s (see " +
                                     log_path + ")");
        }
        char buffer[256];
        const ssize_t n = read(stdout_fd_, buffer, sizeof buffer);
        if (n <= 0) {
            std::string how;
            Running(&how);
            throw std::runtime_error(binary + " ended before listening (" +
                                     (how.empty() ? "stdout closed" : how) + "; see " +
                                     log_path + ")");
        }
        text.append(buffer, size_t(n));
    }
    // The address after `prefix` at the start of a line of `text`.
    auto address_after = [&](const std::string& prefix) {
        const size_t at = text.rfind(prefix, 0) == 0 ? 0 : text.find("\n" + prefix);
        if (at == std::string::npos)
            throw std::runtime_error(binary + ": no line '" + prefix +
                                     "HOST:PORT' in: " + text);
        const size_t begin = text.find(prefix, at) + prefix.size();
        return text.substr(begin, text.find('\n', begin) - begin);
    };
    address_ = address_after("listening on ");
    if (metrics) metrics_address_ = address_after("metrics on ");
}

ServerProcess::~ServerProcess() {
    if (pid_ > 0 && !exited_) {
        kill(pid_, SIGKILL);
        waitpid(pid_, &status_, 0);
    }
    if (stdout_fd_ >= 0) close(stdout_fd_);
}

bool ServerProcess::Running(std::string* how) {
    if (!exited_ && waitpid(pid_, &status_, WNOHANG) == pid_) exited_ = true;
    if (exited_ && how) *how = Describe(status_);
    return !exited_;
}

bool ServerProcess::Stop(double timeout, std::string* how, double* seconds) {
    const auto t0 = Clock::now();
    if (Running(nullptr)) {
        kill(pid_, SIGTERM);
        const auto deadline = t0 + std::chrono::duration<double>(timeout);
        while (Running(nullptr) && Clock::now() < deadline)
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        if (Running(nullptr)) {
            kill(pid_, SIGKILL);
            waitpid(pid_, &status_, 0);
            exited_ = true;
            *how = "did not exit within " + std::to_string(timeout) +
                   " s of SIGTERM; killed";
            *seconds = std::chrono::duration<double>(Clock::now() - t0).count();
            return false;
        }
    }
    *seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    *how = Describe(status_);
    return WIFEXITED(status_) && WEXITSTATUS(status_) == 0;
}

}  // namespace rad::soak
