// File: tests/cancel_util.h
// Runs an engine call under a stop token and reports how it ended, for the tests that
// check that the long deterministic computations (form factors, spectral radii, the
// Neumann series, predictions) honour a stop: they must throw kCancelled, and soon.
#pragma once

#include <gtest/gtest.h>

#include <chrono>
#include <stop_token>
#include <thread>

#include "engine/error.h"

namespace rad::testing {

// Seconds `fn(token)` takes.
template <typename Fn>
double SecondsOf(Fn&& fn, std::stop_token token = {}) {
    const auto t0 = std::chrono::steady_clock::now();
    fn(token);
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Calls `fn(token)` with a token whose stop is requested from another thread after
// `delay` (at once for a zero delay), expects rad::Error(kCancelled), and returns the
// seconds from the call until it threw.
template <typename Fn>
double SecondsUntilCancelled(Fn&& fn, std::chrono::milliseconds delay) {
    std::stop_source source;
    if (delay.count() == 0) source.request_stop();
    std::jthread stopper([&] {
        if (delay.count() == 0) return;
        std::this_thread::sleep_for(delay);
        source.request_stop();
    });
    const auto t0 = std::chrono::steady_clock::now();
    try {
        fn(source.get_token());
        ADD_FAILURE() << "returned although a stop was requested";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kCancelled) << e.what();
    }
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace rad::testing
