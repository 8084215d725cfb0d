// The service tests' main: GoogleTest, with the server's log lowered to
// RADIOSITY_TEST_LOG_LEVEL (warnings by default; nothing for a test that provokes errors
// on purpose) so that a run shows the tests, not the server's routine lines.
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

int main(int argc, char** argv) {
    ::testing::InitGoogleTest(&argc, argv);
    spdlog::set_level(spdlog::level::RADIOSITY_TEST_LOG_LEVEL);
    return RUN_ALL_TESTS();
}
