// File: tests/engine/output_test.cc
// What a solve writes (engine/output.h): the CSV reads back to the same doubles bit for
// bit, a malformed CSV is refused naming its line, and a file that cannot be written is a
// failure of the machine (kInternal) that names the path and the operating system's
// reason.
#include "engine/output.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <bit>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "engine/builtin_scenes.h"
#include "engine/error.h"

namespace rad {
namespace {

namespace fs = std::filesystem;

// A fresh directory for this test's files, removed at the end.
class TempDir {
  public:
    TempDir() {
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        path_ = fs::path(::testing::TempDir()) /
                ("output_test_" + std::to_string(getpid()) + "_" + info->name());
        fs::remove_all(path_);
        fs::create_directories(path_);
    }
    ~TempDir() { fs::remove_all(path_); }
    std::string File(const std::string& name) const { return (path_ / name).string(); }

  private:
    fs::path path_;
};

std::string ReadAll(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

void WriteText(const std::string& path, const std::string& text) {
    std::ofstream(path, std::ios::binary) << text;
}

Scene Box() { return MakeBuiltinScene("builtin:box", {}); }  // 6 patches

// Expects `f` to throw rad::Error with `code` and exactly `message`.
void ExpectError(const std::function<void()>& f, ErrorCode code,
                 const std::string& message) {
    try {
        f();
        ADD_FAILURE() << "no error; expected: " << message;
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), code) << e.what();
        EXPECT_EQ(std::string(e.what()), message);
    }
}

// Results whose numbers are hard to print exactly: thirds, sums that are not what they
// look like, the smallest subnormal, the largest finite double, -0.
std::vector<PatchResult> AwkwardResults(size_t n) {
    const std::vector<double> values = {1.0 / 3,
                                        0.1 + 0.2,
                                        std::numeric_limits<double>::denorm_min(),
                                        std::numeric_limits<double>::max(),
                                        -0.0,
                                        2.0 / 3 * 1e-300,
                                        123456789.0123456789,
                                        std::nextafter(1.0, 2.0),
                                        0.0};
    std::vector<PatchResult> r(n);
    size_t k = 0;
    for (PatchResult& p : r) {
        for (int c = 0; c < 3; ++c) p.radiosity[c] = values[k++ % values.size()];
        for (int c = 0; c < 3; ++c) p.variance[c] = values[k++ % values.size()];
    }
    return r;
}

bool SameBits(double a, double b) {
    return std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b);
}

const char kHeader[] = "patch,face,area,B_r,B_g,B_b,var_r,var_g,var_b\n";

// A well-formed CSV row for patch i of Box().
std::string Row(int i) {
    return std::to_string(i) + "," + std::to_string(i) + ",1,1,1,1,0,0,0\n";
}

TEST(Output, CsvReadsBackBitForBit) {
    TempDir dir;
    Scene scene = Box();
    const std::vector<PatchResult> written = AwkwardResults(scene.num_patches());
    const std::string path = dir.File("r.csv");
    WriteCsvFile(path, scene, written);
    const std::vector<PatchResult> read = ReadCsvFile(path, scene);
    ASSERT_EQ(read.size(), written.size());
    for (size_t i = 0; i < read.size(); ++i) {
        for (int c = 0; c < 3; ++c) {
            EXPECT_TRUE(SameBits(read[i].radiosity[c], written[i].radiosity[c]))
                << "patch " << i << " B channel " << c;
            EXPECT_TRUE(SameBits(read[i].variance[c], written[i].variance[c]))
                << "patch " << i << " var channel " << c;
        }
    }
}

TEST(Output, CsvFileHoldsExactlyWhatWriteCsvWrites) {
    TempDir dir;
    Scene scene = Box();
    const std::vector<PatchResult> results = AwkwardResults(scene.num_patches());
    std::ostringstream s;
    WriteCsv(s, scene, results);
    WriteCsvFile(dir.File("r.csv"), scene, results);
    EXPECT_EQ(ReadAll(dir.File("r.csv")), s.str());
    EXPECT_EQ(s.str().rfind(kHeader, 0), 0u);
}

TEST(Output, MalformedCsvIsRefusedNamingTheLine) {
    TempDir dir;
    Scene scene = Box();
    const std::string p = dir.File("bad.csv");

    WriteText(p, "patch,B\n" + Row(0));
    ExpectError(
        [&] { ReadCsvFile(p, scene); }, ErrorCode::kInvalidArgument,
        "result file " + p +
            ":1: not a radiosity CSV (header patch,face,area,B_r,B_g,B_b,... expected)");

    WriteText(p, kHeader + Row(0) + "1,1,1,1,x,1,0,0,0\n");
    ExpectError([&] { ReadCsvFile(p, scene); }, ErrorCode::kInvalidArgument,
                "result file " + p + ":3: expected 9 comma-separated numbers");

    WriteText(p, kHeader + Row(0) + Row(1) + "2,2,1,1,1,1,0,0\n");  // 8 numbers
    ExpectError([&] { ReadCsvFile(p, scene); }, ErrorCode::kInvalidArgument,
                "result file " + p + ":4: expected 9 comma-separated numbers");

    WriteText(p, kHeader + Row(0) + Row(2));
    ExpectError([&] { ReadCsvFile(p, scene); }, ErrorCode::kInvalidArgument,
                "result file " + p + ":3: patches must be listed in order");

    WriteText(p, kHeader + Row(0) + Row(1));
    ExpectError([&] { ReadCsvFile(p, scene); }, ErrorCode::kInvalidArgument,
                "result file " + p + " has 2 patches; the scene has 6");

    ExpectError([&] { ReadCsvFile(dir.File("absent.csv"), scene); }, ErrorCode::kNotFound,
                "result file " + dir.File("absent.csv") + ": cannot open");
}

TEST(Output, WriteFileBytesWritesExactlyTheBytes) {
    TempDir dir;
    const std::string path = dir.File("bytes.bin");
    WriteText(path, "an older and longer content that must go");
    const std::string bytes("a\0b\nc\r\n\xff", 8);
    WriteFileBytes(path, bytes);
    EXPECT_EQ(ReadAll(path), bytes);
}

TEST(Output, WriteToMissingDirectoryIsInternalWithPathAndReason) {
    TempDir dir;
    const std::string path = dir.File("no_such_dir") + "/x.csv";
    const std::string message = "cannot write " + path + ": " +
                                std::strerror(ENOENT);  // "No such file or directory"
    ExpectError([&] { WriteFileBytes(path, "x"); }, ErrorCode::kInternal, message);

    Scene scene = Box();
    const std::vector<PatchResult> results(scene.num_patches());
    ExpectError([&] { WriteCsvFile(path, scene, results); }, ErrorCode::kInternal,
                message);

    const std::string png = dir.File("no_such_dir") + "/x.png";
    auto caster = MakeEmbreeRayCaster(scene);
    ExpectError(
        [&] {
            WritePng(png, scene, *caster, results, {8, 8, 1});
        },
        ErrorCode::kInternal, "cannot write " + png + ": " + std::strerror(ENOENT));
    EXPECT_FALSE(fs::exists(dir.File("no_such_dir")));
}

TEST(Output, WriteToADirectoryIsInternalWithTheReason) {
    TempDir dir;
    ExpectError([&] { WriteFileBytes(dir.File(""), "x"); }, ErrorCode::kInternal,
                "cannot write " + dir.File("") + ": " + std::strerror(EISDIR));
}

}  // namespace
}  // namespace rad
