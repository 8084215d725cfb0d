// File: checkpoint.h
// Checkpoints of a progressive solve (README.md, "Checkpoints"): everything that decides
// the rest of a solve's paths and sums, written at a batch boundary, so that a solve
// restored from one ends with the same sums, bit for bit, as one that never stopped.
//
// The file is a sealed container: an 8-byte magic, a format version, the payload's kind
// and length, and a 64-bit hash of the payload, then the payload. Opening one checks
// all of these before anything is read out of it, and every length inside is checked
// against the bytes left before anything is allocated, so a truncated or corrupt file is
// a clear error (rad::Error, kInvalidArgument, naming the file and what is wrong), never
// a crash or a huge allocation. Files are written atomically: a temporary file beside
// the target, written and fsync'd, renamed over it, and the directory fsync'd, so that a
// kill -9 at any moment leaves the old checkpoint or the new one, never half of one.
//
// What a solve's checkpoint holds beside its state (fingerprint, running time) is
// solve_checkpoint.h's; the state itself is saved by the units that own it
// (ProgressiveSolve, Solver, Accumulator), with the pieces below.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <type_traits>
#include <utility>
#include <vector>

#include "engine/error.h"
#include "engine/survival.h"
#include "engine/walk_options.h"

namespace rad {

// The format written. Version 2 added adaptive solves' elements (their options and mesh,
// and the next refinement pass), which only an adaptive solve's state holds: any other
// state is laid out as in version 1, which is still read.
inline constexpr uint32_t kCheckpointVersion = 2;
inline constexpr uint32_t kOldestCheckpointVersion = 1;
// What a sealed payload holds (the container says, so that one kind is never read as
// another).
enum class CheckpointKind : uint32_t {
    kOfflineSolve = 1,  // the CLI's --checkpoint: fingerprint, running time, solve state
    kSolveState = 2,    // a ProgressiveSolve's state alone (the service wraps it)
    kServiceScene = 3,  // the service's: a scene's source (service/state_dir.h)
    kServiceSolve = 4,  // the service's: a solve's request, state and core
};

// The bytes of a payload, appended field by field in the machine's byte order
// (checkpoints are for resuming on the same kind of machine).
class CheckpointWriter {
  public:
    CheckpointWriter() = default;
    // A payload that SealInPlace makes a checkpoint of: room for the container's header
    // first, and the memory of `buffer` (a spare from AsyncFileWriter) reused. A large
    // state written into fresh memory every few seconds costs its page faults each time,
    // ten times what copying it costs.
    static CheckpointWriter ForSealing(std::string buffer = {});

    void U8(uint8_t v) { Raw(&v, 1); }
    void U32(uint32_t v) { Raw(&v, sizeof v); }
    void U64(uint64_t v) { Raw(&v, sizeof v); }
    void F64(double v) { Raw(&v, sizeof v); }
    void Bool(bool v) { U8(v ? 1 : 0); }
    void Str(std::string_view s) {
        U64(s.size());
        Raw(s.data(), s.size());
    }
    // A vector of trivially copyable values: its count, then its bytes.
    template <typename T>
    void Vector(const std::vector<T>& v) {
        static_assert(std::is_trivially_copyable_v<T>);
        U64(v.size());
        Raw(v.data(), v.size() * sizeof(T));
    }
    template <typename T>
    void Pod(const T& v) {
        static_assert(std::is_trivially_copyable_v<T>);
        Raw(&v, sizeof v);
    }
    // Room for n bytes in all, so that a payload of known size is not grown (and copied)
    // step by step.
    void Reserve(size_t n) { bytes_.reserve(n); }
    const std::string& bytes() const { return bytes_; }
    std::string Take() { return std::move(bytes_); }

  private:
    void Raw(const void* p, size_t n) { bytes_.append(static_cast<const char*>(p), n); }
    std::string bytes_;
};

// Reads what a CheckpointWriter wrote. Every read checks the bytes left first; a short
// or inconsistent payload throws kInvalidArgument naming `what` (the file).
class CheckpointReader {
  public:
    CheckpointReader(std::string_view payload, std::string what)
        : data_(payload), what_(std::move(what)) {}

    uint8_t U8() { return Get<uint8_t>(); }
    uint32_t U32() { return Get<uint32_t>(); }
    uint64_t U64() { return Get<uint64_t>(); }
    double F64() { return Get<double>(); }
    bool Bool();
    std::string Str();
    template <typename T>
    std::vector<T> Vector() {
        static_assert(std::is_trivially_copyable_v<T>);
        const uint64_t n = U64();
        if (n > left() / sizeof(T)) {
            Fail("a list of " + std::to_string(n) + " entries is longer than the file");
        }
        std::vector<T> v(n);
        if (n) std::memcpy(v.data(), data_.data() + at_, n * sizeof(T));
        at_ += n * sizeof(T);
        return v;
    }
    // A vector that must have `n` entries (one per patch, say).
    template <typename T>
    std::vector<T> Vector(size_t n, const char* field) {
        std::vector<T> v = Vector<T>();
        if (v.size() != n) {
            Fail(std::string(field) + " has " + std::to_string(v.size()) +
                 " entries where " + std::to_string(n) + " were expected");
        }
        return v;
    }
    template <typename T>
    T Pod() {
        return Get<T>();
    }
    size_t left() const { return data_.size() - at_; }
    // Throws unless every byte was read.
    void ExpectEnd() const;
    [[noreturn]] void Fail(const std::string& why) const;
    const std::string& what() const { return what_; }

  private:
    template <typename T>
    T Get() {
        static_assert(std::is_trivially_copyable_v<T>);
        if (left() < sizeof(T)) Fail("it ends in the middle of a field (truncated?)");
        T v;
        std::memcpy(&v, data_.data() + at_, sizeof(T));
        at_ += sizeof(T);
        return v;
    }
    std::string_view data_;
    size_t at_ = 0;
    std::string what_;
};

// A 64-bit hash of bytes (not cryptographic: it detects damage, not tampering).
uint64_t CheckpointHash(std::string_view bytes, uint64_t seed = 0);

// Wraps a payload in the container; opens one, checking magic, version, kind, length
// and hash, and returns the payload (a view into `file`). `what` names the file in
// errors.
std::string SealCheckpoint(CheckpointKind kind, std::string_view payload);
// The same for a writer made by ForSealing, without copying its payload.
std::string SealInPlace(CheckpointKind kind, CheckpointWriter&& out);
std::string_view OpenCheckpoint(std::string_view file, CheckpointKind kind,
                                const std::string& what);

// Writes `bytes` to `path` atomically (temporary file, fsync, rename, directory fsync).
// Throws kInternal naming the path and the system's reason.
void WriteFileAtomically(const std::string& path, std::string_view bytes);
// The whole file, or kNotFound / kInternal naming it.
std::string ReadWholeFile(const std::string& path);

// Writes files atomically (WriteFileAtomically) on a thread of its own, so that a solve
// does not wait for the disk: an fsync takes tens of milliseconds, which every few
// seconds would be a few per cent of a solve's time, while handing the bytes over takes
// well under one. What is submitted for a path replaces what is still waiting for it (the
// newest state wins); a kill leaves the file as the last completed write left it.
class AsyncFileWriter {
  public:
    // With `keep_spare`, the memory of the latest bytes written is kept for TakeSpare
    // (a writer of one file over and over: the CLI's checkpoint).
    explicit AsyncFileWriter(bool keep_spare = false);
    ~AsyncFileWriter();  // writes what is waiting, then stops
    AsyncFileWriter(const AsyncFileWriter&) = delete;
    AsyncFileWriter& operator=(const AsyncFileWriter&) = delete;

    // Queues `bytes` for `path`. Throws the error of an earlier write that failed (once).
    void Submit(const std::string& path, std::string bytes);
    // Waits until everything submitted is written; throws the first error since the
    // last Submit or Flush.
    void Flush();
    // Drops what waits for `path`, waits for a write of it in progress and removes the
    // file, so that nothing written before brings it back.
    void Remove(const std::string& path);
    // The memory of the latest bytes written, emptied, for the next ones
    // (CheckpointWriter::ForSealing); empty when there is none.
    std::string TakeSpare();

  private:
    void Loop();
    void ThrowPendingError();  // mu_ held

    std::mutex mu_;
    std::condition_variable wake_, idle_;
    std::map<std::string, std::string> waiting_;
    std::string writing_;  // the path being written, or empty
    const bool keep_spare_;
    std::string spare_;  // the latest bytes written, kept for their memory
    std::string error_;
    bool quit_ = false;
    std::thread thread_;
};

// The pieces a solve's state is made of, for the engine's Save/Restore hooks and the
// service's own files.
void Write(CheckpointWriter& out, const WalkOptions& w);
WalkOptions ReadWalkOptions(CheckpointReader& in, size_t num_patches);
void Write(CheckpointWriter& out, const SurvivalPolicy& p);
SurvivalPolicy ReadSurvivalPolicy(CheckpointReader& in, size_t num_patches);
void Write(CheckpointWriter& out, const PolicySpec& p);
PolicySpec ReadPolicySpec(CheckpointReader& in);

}  // namespace rad
