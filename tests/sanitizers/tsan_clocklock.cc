// File: tests/sanitizers/tsan_clocklock.cc
// Linked into every executable of a TSan build only (CMakeLists.txt). clang 14's TSan
// intercepts pthread_mutex_timedlock but not pthread_mutex_clocklock, which libstdc++ 12's
// std::timed_mutex::try_lock_for calls: TSan then never sees such a lock taken, reports its
// unlock as "unlock of an unlocked mutex" and misses the happens-before edge it makes. This
// definition, taking precedence over glibc's, does the same wait as a timedlock on the
// realtime clock, which TSan does intercept.
#include <pthread.h>
#include <time.h>

extern "C" int pthread_mutex_clocklock(pthread_mutex_t* mutex, clockid_t clock,
                                       const struct timespec* deadline) {
    if (clock == CLOCK_REALTIME) return pthread_mutex_timedlock(mutex, deadline);
    // The same remaining time, measured from now on the realtime clock.
    timespec now_clock, now_real;
    clock_gettime(clock, &now_clock);
    clock_gettime(CLOCK_REALTIME, &now_real);
    const long long left = (deadline->tv_sec - now_clock.tv_sec) * 1000000000LL +
                           (deadline->tv_nsec - now_clock.tv_nsec);
    const long long at = now_real.tv_sec * 1000000000LL + now_real.tv_nsec + left;
    const timespec real_deadline{time_t(at / 1000000000LL), long(at % 1000000000LL)};
    return pthread_mutex_timedlock(mutex, &real_deadline);
}
