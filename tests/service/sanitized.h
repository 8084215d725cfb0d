// File: tests/service/sanitized.h
// Whether this build runs under ASan or TSan, for the few checks whose figures a
// sanitizer's runtime changes (memory it holds of its own, instrumented code several
// times slower than the rest of the process).
#pragma once

namespace rad::service::testing {

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
inline constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
inline constexpr bool kSanitized = true;
#else
inline constexpr bool kSanitized = false;
#endif
#else
inline constexpr bool kSanitized = false;
#endif

}  // namespace rad::service::testing
