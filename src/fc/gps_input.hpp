// GPS_INPUT output: what orthonav tells the autopilot its position is. A dedicated timer thread
// asks a provider for the estimate valid now, checks it, and sends it at a fixed 5-10 Hz.
//
// No valid estimate => nothing is sent (not a fix_type-0 message). Stopping lets ArduPilot's own
// GPS timeout (fix lost after ~4 s) and EKF dead reckoning take over, no byte on the wire can be
// misread as a position, and output resumes within one tick when the estimate returns (S2).
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "fc/clock.hpp"
#include "mavlink/messages.hpp"

namespace orthonav::fc {

// The estimate in the autopilot's terms. Optional parts that are absent are flagged "ignore".
struct GpsOutput {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_msl_m = 0.0;         // metres above mean sea level (not mm, not ellipsoid)
  double horiz_accuracy_m = 0.0;  // 1-sigma horizontal, honest: EKF3 weights the fix by it
  double hdop = 0.0;              // always sent: with HDOP ignored EKF3 refuses the GPS
  uint8_t fix_type = 3;           // GPS_FIX_TYPE; EKF3 fuses only >= 3
  uint8_t satellites_visible = 0; // EKF3 starts fusing only with >= 6
  std::optional<double> vn_mps, ve_mps;   // both or neither (VEL_HORIZ)
  std::optional<double> vd_mps;           // used by ArduPilot only together with vn/ve
  std::optional<double> speed_accuracy_mps;
  std::optional<double> vert_accuracy_m;
  std::optional<double> vdop;
};

struct GpsInputConfig {
  double rate_hz = 10.0;          // 5..10: below 5 Hz ArduPilot marks the GPS unhealthy
  uint8_t gps_id = 0;             // zero-based instance whose GPSn_TYPE is 14 (MAVLink)
  int leap_seconds = 18;
  int realtime_priority = 0;      // >0: try SCHED_FIFO at this priority for the timer thread
  double max_speed_mps = 150.0;   // larger velocities are treated as a broken estimate
  double min_alt_msl_m = -500.0;
  double max_alt_msl_m = 20000.0;
  double max_accuracy_m = 10000.0;
};

enum class GpsDrop : uint8_t { kNone = 0, kPosition, kAltitude, kVelocity, kAccuracy, kDop, kFixType, kClock, kCount };
const char* to_string(GpsDrop d);

// Why `out` must not be sent, or kNone. Never-send rules: non-finite or out-of-range lat/lon, the
// exact 0,0 of an uninitialised value, altitude outside the configured band, velocity not finite
// or faster than max_speed, accuracies not finite/positive, hdop/vdop outside (0, 99], fix_type > 8.
GpsDrop validate(const GpsOutput& out, const GpsInputConfig& cfg);

// The message for `out` at `now` (time_usec = Unix us; week/ms from the wall clock; yaw 0 = not
// provided). Precondition: validate() returned kNone and the wall clock is past the GPS epoch.
mavlink::GpsInput build_gps_input(const GpsOutput& out, const GpsInputConfig& cfg, const TimeSample& now);

using GpsProvider = std::function<std::optional<GpsOutput>(const TimeSample& now)>;
// Sends the message; false when the link dropped it.
using GpsSink = std::function<bool(const mavlink::GpsInput& msg)>;

struct GpsInputStats {
  uint64_t ticks = 0;
  uint64_t sent = 0;
  uint64_t no_estimate = 0;          // provider had nothing valid: nothing sent, by design
  uint64_t dropped_invalid = 0;      // provider gave something we refused to send
  std::array<uint64_t, static_cast<std::size_t>(GpsDrop::kCount)> dropped_by_reason{};
  uint64_t send_failed = 0;          // link down or busy
  uint64_t provider_errors = 0;      // provider threw
  uint64_t late_ticks = 0;           // woke more than one period late
  uint64_t gaps_over_200ms = 0;      // between consecutive sends
  double gap_p50_ms = 0, gap_p99_ms = 0, gap_max_ms = 0;
  uint64_t gap_count = 0;
  bool realtime = false;
  bool sending = false;              // the last tick sent a message
};

class GpsInputLoop {
 public:
  // Throws std::invalid_argument when rate_hz is outside 5..10.
  GpsInputLoop(GpsInputConfig cfg, GpsProvider provider, GpsSink sink, ClockFn clock = system_now);
  ~GpsInputLoop();
  GpsInputLoop(const GpsInputLoop&) = delete;
  GpsInputLoop& operator=(const GpsInputLoop&) = delete;

  void start();
  void stop();
  // One tick, synchronously (the thread calls this; tests may too).
  void tick();
  GpsInputStats stats() const;

 private:
  void run();
  void record_gap(std::chrono::steady_clock::time_point sent_at);

  GpsInputConfig cfg_;
  GpsProvider provider_;
  GpsSink sink_;
  ClockFn clock_;

  std::atomic<bool> running_{false};
  std::mutex wait_mutex_;  // only for the stop signal; never held while sending
  std::condition_variable wait_cv_;
  std::thread thread_;

  // Written by the timer thread only; read by stats() from anywhere.
  static constexpr std::size_t kGapBins = 1001;  // 1 ms bins, last = >= 1000 ms
  std::array<std::atomic<uint32_t>, kGapBins> gap_hist_{};
  std::atomic<uint64_t> gap_count_{0}, gap_max_us_{0}, gaps_over_200ms_{0};
  std::atomic<uint64_t> ticks_{0}, sent_{0}, no_estimate_{0}, dropped_invalid_{0}, send_failed_{0}, provider_errors_{0},
      late_ticks_{0};
  std::array<std::atomic<uint64_t>, static_cast<std::size_t>(GpsDrop::kCount)> dropped_by_reason_{};
  std::atomic<bool> realtime_{false}, sending_{false};
  std::optional<std::chrono::steady_clock::time_point> last_sent_;
  uint64_t invalid_logged_ = 0;
};

}  // namespace orthonav::fc
