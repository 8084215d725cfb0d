#include "engine/checkpoint.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace rad {
namespace {

// "RADCKPT" and a zero: what a checkpoint starts with.
constexpr char kMagic[8] = {'R', 'A', 'D', 'C', 'K', 'P', 'T', '\0'};
// magic, version, kind, payload length, payload hash.
constexpr size_t kHeaderBytes = 8 + 4 + 4 + 8 + 8;

std::string SystemError() { return std::strerror(errno); }

[[noreturn]] void FailIo(const std::string& what, const std::string& path) {
    throw Error(ErrorCode::kInternal,
                "cannot " + what + " " + path + ": " + SystemError());
}

uint64_t Mix(uint64_t h) {
    // The finalizer of splitmix64: every input bit reaches every output bit.
    h ^= h >> 30;
    h *= 0xbf58476d1ce4e5b9ull;
    h ^= h >> 27;
    h *= 0x94d049bb133111ebull;
    h ^= h >> 31;
    return h;
}

}  // namespace

bool CheckpointReader::Bool() {
    const uint8_t v = U8();
    if (v > 1) Fail("a flag holds " + std::to_string(v) + ", not 0 or 1");
    return v == 1;
}

std::string CheckpointReader::Str() {
    const uint64_t n = U64();
    if (n > left())
        Fail("a text of " + std::to_string(n) + " bytes is longer than the file");
    std::string s(data_.substr(at_, n));
    at_ += n;
    return s;
}

void CheckpointReader::ExpectEnd() const {
    if (left() != 0) Fail(std::to_string(left()) + " bytes are left over at its end");
}

void CheckpointReader::Fail(const std::string& why) const {
    ThrowInvalid("checkpoint " + what_ + " is corrupt: " + why);
}

uint64_t CheckpointHash(std::string_view bytes, uint64_t seed) {
    // Eight bytes at a time, each word mixed into the state (so that a sum of states
    // cannot cancel a changed word), the length last: a few GB/s, which keeps hashing a
    // large accumulator's sums a small part of writing them.
    uint64_t h = Mix(seed ^ 0x243f6a8885a308d3ull);
    size_t i = 0;
    for (; i + 8 <= bytes.size(); i += 8) {
        uint64_t w;
        std::memcpy(&w, bytes.data() + i, 8);
        h = Mix(h ^ w) + 0x9e3779b97f4a7c15ull;
    }
    uint64_t tail = 0;
    std::memcpy(&tail, bytes.data() + i, bytes.size() - i);
    h = Mix(h ^ tail ^ (uint64_t(bytes.size() - i) << 56));
    return Mix(h ^ uint64_t(bytes.size()));
}

namespace {

CheckpointWriter Header(CheckpointKind kind, std::string_view payload) {
    CheckpointWriter w;
    for (char c : kMagic) w.U8(uint8_t(c));
    w.U32(kCheckpointVersion);
    w.U32(uint32_t(kind));
    w.U64(payload.size());
    w.U64(CheckpointHash(payload));
    return w;
}

}  // namespace

CheckpointWriter CheckpointWriter::ForSealing(std::string buffer) {
    CheckpointWriter w;
    w.bytes_ = std::move(buffer);
    w.bytes_.assign(kHeaderBytes, '\0');  // keeps the buffer's memory
    return w;
}

std::string SealCheckpoint(CheckpointKind kind, std::string_view payload) {
    std::string out = Header(kind, payload).Take();
    out.append(payload);
    return out;
}

std::string SealInPlace(CheckpointKind kind, CheckpointWriter&& out) {
    std::string bytes = out.Take();
    if (bytes.size() < kHeaderBytes) {
        throw Error(ErrorCode::kInternal, "checkpoint: sealed without room for its header");
    }
    const std::string header =
        Header(kind, std::string_view(bytes).substr(kHeaderBytes)).Take();
    bytes.replace(0, kHeaderBytes, header);
    return bytes;
}

std::string_view OpenCheckpoint(std::string_view file, CheckpointKind kind,
                                const std::string& what) {
    auto fail = [&](const std::string& why) {
        ThrowInvalid("checkpoint " + what + " is " + why);
    };
    if (file.size() < sizeof kMagic || std::memcmp(file.data(), kMagic, sizeof kMagic)) {
        fail("not a radiosity checkpoint (it does not start with RADCKPT)");
    }
    if (file.size() < kHeaderBytes) {
        fail("truncated: " + std::to_string(file.size()) + " bytes, shorter than its " +
             std::to_string(kHeaderBytes) + "-byte header");
    }
    CheckpointReader h(file.substr(sizeof kMagic, kHeaderBytes - sizeof kMagic), what);
    const uint32_t version = h.U32();
    const uint32_t stored_kind = h.U32();
    const uint64_t length = h.U64();
    const uint64_t hash = h.U64();
    if (version < kOldestCheckpointVersion || version > kCheckpointVersion) {
        fail("of format version " + std::to_string(version) +
             "; this build reads versions " + std::to_string(kOldestCheckpointVersion) +
             " to " + std::to_string(kCheckpointVersion));
    }
    if (stored_kind != uint32_t(kind)) {
        fail("of another kind (" + std::to_string(stored_kind) + ", expected " +
             std::to_string(uint32_t(kind)) + ")");
    }
    const uint64_t have = file.size() - kHeaderBytes;
    if (length != have) {
        fail(length > have ? "truncated: its header promises " + std::to_string(length) +
                                 " bytes of state, the file holds " + std::to_string(have)
                           : "corrupt: " + std::to_string(have - length) +
                                 " bytes follow the state its header describes");
    }
    const std::string_view payload = file.substr(kHeaderBytes);
    if (CheckpointHash(payload) != hash) {
        fail("corrupt: its contents do not match their checksum");
    }
    return payload;
}

void WriteFileAtomically(const std::string& path, std::string_view bytes) {
    const std::filesystem::path target(path);
    std::filesystem::path dir = target.parent_path();
    if (dir.empty()) dir = ".";
    // A name of its own per process, so that two writers never share a temporary file.
    const std::string temp = path + ".tmp." + std::to_string(getpid());
    const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) FailIo("write", temp);
    size_t done = 0;
    while (done < bytes.size()) {
        const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
        if (n < 0) {
            if (errno == EINTR) continue;
            const std::string why = SystemError();
            ::close(fd);
            ::unlink(temp.c_str());
            throw Error(ErrorCode::kInternal, "cannot write " + temp + ": " + why);
        }
        done += size_t(n);
    }
    // The data must be on disk before the rename makes it the checkpoint; the directory
    // after, so that the new name survives a crash too.
    if (::fsync(fd) != 0 || ::close(fd) != 0) {
        const std::string why = SystemError();
        ::unlink(temp.c_str());
        throw Error(ErrorCode::kInternal, "cannot write " + temp + ": " + why);
    }
    if (::rename(temp.c_str(), path.c_str()) != 0) {
        const std::string why = SystemError();
        ::unlink(temp.c_str());
        throw Error(ErrorCode::kInternal,
                    "cannot rename " + temp + " to " + path + ": " + why);
    }
    const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
        ::fsync(dfd);
        ::close(dfd);
    }
}

std::string ReadWholeFile(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        if (!std::filesystem::exists(path)) {
            throw Error(ErrorCode::kNotFound, "cannot read " + path + ": no such file");
        }
        FailIo("read", path);
    }
    std::ostringstream s;
    s << in.rdbuf();
    if (in.bad()) FailIo("read", path);
    return std::move(s).str();
}

AsyncFileWriter::AsyncFileWriter(bool keep_spare)
    : keep_spare_(keep_spare), thread_([this] { Loop(); }) {}

AsyncFileWriter::~AsyncFileWriter() {
    {
        std::lock_guard lock(mu_);
        quit_ = true;
    }
    wake_.notify_all();
    thread_.join();
}

void AsyncFileWriter::ThrowPendingError() {
    if (error_.empty()) return;
    throw Error(ErrorCode::kInternal, std::exchange(error_, std::string()));
}

void AsyncFileWriter::Submit(const std::string& path, std::string bytes) {
    {
        std::lock_guard lock(mu_);
        ThrowPendingError();
        waiting_[path] = std::move(bytes);
    }
    wake_.notify_all();
}

void AsyncFileWriter::Flush() {
    std::unique_lock lock(mu_);
    idle_.wait(lock, [&] { return waiting_.empty() && writing_.empty(); });
    ThrowPendingError();
}

void AsyncFileWriter::Remove(const std::string& path) {
    std::unique_lock lock(mu_);
    waiting_.erase(path);
    idle_.wait(lock, [&] { return writing_ != path; });
    ::unlink(path.c_str());
}

std::string AsyncFileWriter::TakeSpare() {
    std::lock_guard lock(mu_);
    std::string spare = std::move(spare_);
    spare_ = std::string();
    spare.clear();
    return spare;
}

void AsyncFileWriter::Loop() {
    std::unique_lock lock(mu_);
    for (;;) {
        wake_.wait(lock, [&] { return quit_ || !waiting_.empty(); });
        if (waiting_.empty()) return;  // quit_, and everything written
        auto it = waiting_.begin();
        writing_ = it->first;
        const std::string path = writing_;
        std::string bytes = std::move(it->second);
        waiting_.erase(it);
        lock.unlock();
        std::string failed;
        try {
            WriteFileAtomically(path, bytes);
        } catch (const std::exception& e) {
            failed = e.what();
        }
        lock.lock();
        if (keep_spare_) spare_ = std::move(bytes);
        if (!failed.empty() && error_.empty()) error_ = std::move(failed);
        writing_.clear();
        idle_.notify_all();
    }
}

void Write(CheckpointWriter& out, const WalkOptions& w) {
    out.U8(uint8_t(w.estimator));
    out.U8(uint8_t(w.starts));
    out.U8(uint8_t(w.transition));
    out.U8(uint8_t(w.sampler));
    out.Bool(w.light_sampling);
    out.U64(w.seed);
    out.Vector(w.start_patches);
    out.U32(uint32_t(w.lanes));
}

WalkOptions ReadWalkOptions(CheckpointReader& in, size_t num_patches) {
    WalkOptions w;
    auto choice = [&](int count, const char* field) {
        const uint8_t v = in.U8();
        if (v >= count) in.Fail(std::string(field) + " holds " + std::to_string(v));
        return v;
    };
    w.estimator = Estimator(choice(2, "the estimator"));
    w.starts = Starts(choice(2, "the starts"));
    w.transition = Transition(choice(2, "the transition"));
    w.sampler = Sampler(choice(3, "the sampler"));
    w.light_sampling = in.Bool();
    w.seed = in.U64();
    w.start_patches = in.Vector<uint32_t>();
    for (uint32_t p : w.start_patches) {
        if (p >= num_patches) {
            in.Fail("a start patch " + std::to_string(p) + " is not of this scene (" +
                    std::to_string(num_patches) + " patches)");
        }
    }
    w.lanes = int(in.U32());
    return w;
}

void Write(CheckpointWriter& out, const SurvivalPolicy& p) {
    out.Str(p.description);
    out.Vector(p.alpha);
    out.Vector(p.weight_factor);
    out.U32(p.max_length);
    out.Bool(p.clamp);
    out.U64(p.clamped_patches);
    out.F64(p.ratio_ave);
}

SurvivalPolicy ReadSurvivalPolicy(CheckpointReader& in, size_t num_patches) {
    SurvivalPolicy p;
    p.description = in.Str();
    p.alpha = in.Vector<float>(num_patches, "a policy's alpha");
    p.weight_factor = in.Vector<Rgb>(num_patches, "a policy's weight factors");
    for (float a : p.alpha) {
        if (!(a >= 0 && a <= 1)) in.Fail("a policy's alpha holds " + std::to_string(a));
    }
    p.max_length = in.U32();
    p.clamp = in.Bool();
    p.clamped_patches = in.U64();
    p.ratio_ave = in.F64();
    return p;
}

void Write(CheckpointWriter& out, const PolicySpec& p) {
    out.U8(uint8_t(p.kind));
    out.F64(p.constant);
    out.U32(p.max_length);
    out.Str(p.path);
    out.Str(p.region);
    out.Vector(p.values);
    out.Str(p.text);
}

PolicySpec ReadPolicySpec(CheckpointReader& in) {
    PolicySpec p;
    const uint8_t kind = in.U8();
    if (kind > uint8_t(PolicySpec::Kind::kImportanceDriven)) {
        in.Fail("a policy's kind holds " + std::to_string(kind));
    }
    p.kind = PolicySpec::Kind(kind);
    p.constant = in.F64();
    p.max_length = in.U32();
    p.path = in.Str();
    p.region = in.Str();
    p.values = in.Vector<float>();
    p.text = in.Str();
    return p;
}

}  // namespace rad
