// Time as the flight-controller link sees it: wall time (for GPS week/ms and tlog stamps) and a
// monotonic time (our "t_s" clock for samples and scheduling). Passed in as a function so tests
// can fix both.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>

namespace orthonav::fc {

struct TimeSample {
  std::chrono::system_clock::time_point wall;
  std::chrono::steady_clock::time_point mono;
};

using ClockFn = std::function<TimeSample()>;

inline TimeSample system_now() { return {std::chrono::system_clock::now(), std::chrono::steady_clock::now()}; }

// Our clock: seconds of the monotonic clock. Every sample handed to the estimator is on it.
inline double to_t_s(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(t.time_since_epoch()).count();
}

inline int64_t to_unix_us(std::chrono::system_clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::microseconds>(t.time_since_epoch()).count();
}

}  // namespace orthonav::fc
