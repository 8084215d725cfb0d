// File: tests/fuzz/replay_main.cc
// The main() of a fuzz harness in the normal (non-libFuzzer) build: runs every file of the
// directories (or files) on the command line through LLVMFuzzerTestOneInput once, so that
// the seed corpus and every committed crash input replay under ctest on any compiler. A
// harness signals a finding by crashing or aborting, exactly as under libFuzzer.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

std::string ReadBytes(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

}  // namespace

int main(int argc, char** argv) {
    namespace fs = std::filesystem;
    std::vector<fs::path> inputs;
    for (int i = 1; i < argc; ++i) {
        const fs::path arg = argv[i];
        if (fs::is_directory(arg)) {
            for (const fs::directory_entry& e : fs::directory_iterator(arg))
                if (e.is_regular_file()) inputs.push_back(e.path());
        } else if (fs::is_regular_file(arg)) {
            inputs.push_back(arg);
        } else {
            // A harness's crash directory exists only once it has had a finding.
            std::cerr << "skipped (not there): " << arg << "\n";
        }
    }
    // Sorted, so that a failure replays in the same order every time.
    std::sort(inputs.begin(), inputs.end());
    if (inputs.empty()) {
        std::cerr << "no inputs: a harness must have a seed corpus\n";
        return 1;
    }
    for (const fs::path& path : inputs) {
        const std::string bytes = ReadBytes(path);
        std::cerr << "running " << path.string() << " (" << bytes.size() << " bytes)\n";
        LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
    }
    std::cout << "replayed " << inputs.size() << " inputs\n";
    return 0;
}
