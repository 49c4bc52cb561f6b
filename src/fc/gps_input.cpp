#include "fc/gps_input.hpp"

#include <pthread.h>
#include <sched.h>

#include <cmath>
#include <stdexcept>

#include "fc/gps_time.hpp"

namespace orthonav::fc {

namespace {
bool finite_in(double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; }
bool opt_ok(const std::optional<double>& v, double lo, double hi) { return !v || finite_in(*v, lo, hi); }
}  // namespace

const char* to_string(GpsDrop d) {
  switch (d) {
    case GpsDrop::kNone: return "none";
    case GpsDrop::kPosition: return "position";
    case GpsDrop::kAltitude: return "altitude";
    case GpsDrop::kVelocity: return "velocity";
    case GpsDrop::kAccuracy: return "accuracy";
    case GpsDrop::kDop: return "dop";
    case GpsDrop::kFixType: return "fix_type";
    case GpsDrop::kClock: return "clock";
    case GpsDrop::kCount: break;
  }
  return "?";
}

GpsDrop validate(const GpsOutput& o, const GpsInputConfig& cfg) {
  if (!finite_in(o.lat_deg, -90.0, 90.0) || !finite_in(o.lon_deg, -180.0, 180.0)) return GpsDrop::kPosition;
  if (o.lat_deg == 0.0 && o.lon_deg == 0.0) return GpsDrop::kPosition;  // an uninitialised value, not a place we fly
  if (!finite_in(o.alt_msl_m, cfg.min_alt_msl_m, cfg.max_alt_msl_m)) return GpsDrop::kAltitude;
  if (o.vn_mps.has_value() != o.ve_mps.has_value()) return GpsDrop::kVelocity;
  const double vmax = cfg.max_speed_mps;
  if (!opt_ok(o.vn_mps, -vmax, vmax) || !opt_ok(o.ve_mps, -vmax, vmax) || !opt_ok(o.vd_mps, -vmax, vmax))
    return GpsDrop::kVelocity;
  if (o.vn_mps && std::hypot(*o.vn_mps, *o.ve_mps) > vmax) return GpsDrop::kVelocity;
  if (!(std::isfinite(o.horiz_accuracy_m) && o.horiz_accuracy_m > 0.0 && o.horiz_accuracy_m <= cfg.max_accuracy_m))
    return GpsDrop::kAccuracy;
  if (o.vert_accuracy_m && !(*o.vert_accuracy_m > 0.0 && *o.vert_accuracy_m <= cfg.max_accuracy_m)) return GpsDrop::kAccuracy;
  if (o.speed_accuracy_mps && !(*o.speed_accuracy_mps > 0.0 && *o.speed_accuracy_mps <= 1000.0)) return GpsDrop::kAccuracy;
  // ArduPilot keeps DOPs as uint16 hundredths.
  if (!(std::isfinite(o.hdop) && o.hdop > 0.0 && o.hdop <= 99.0)) return GpsDrop::kDop;
  if (o.vdop && !(std::isfinite(*o.vdop) && *o.vdop > 0.0 && *o.vdop <= 99.0)) return GpsDrop::kDop;
  if (o.fix_type > 8) return GpsDrop::kFixType;
  return GpsDrop::kNone;
}

mavlink::GpsInput build_gps_input(const GpsOutput& o, const GpsInputConfig& cfg, const TimeSample& now) {
  using namespace mavlink::enums;
  mavlink::GpsInput m;
  const int64_t unix_us = to_unix_us(now.wall);
  m.time_usec = unix_us > 0 ? static_cast<uint64_t>(unix_us) : 0;
  const auto gt = gps_time_from_unix_us(unix_us, cfg.leap_seconds);
  m.time_week = gt ? gt->week : 0;
  m.time_week_ms = gt ? gt->ms_of_week : 0;
  m.gps_id = cfg.gps_id;
  m.fix_type = o.fix_type;
  m.lat = static_cast<int32_t>(std::llround(o.lat_deg * 1e7));
  m.lon = static_cast<int32_t>(std::llround(o.lon_deg * 1e7));
  m.alt = static_cast<float>(o.alt_msl_m);
  m.hdop = static_cast<float>(o.hdop);
  m.horiz_accuracy = static_cast<float>(o.horiz_accuracy_m);
  m.satellites_visible = o.satellites_visible;
  m.yaw = 0;  // 0 = not available: our heading is not meant to be used as GPS yaw

  uint32_t ignore = 0;
  if (o.vdop) m.vdop = static_cast<float>(*o.vdop); else ignore |= GPS_INPUT_IGNORE_FLAG_VDOP;
  if (o.vn_mps && o.ve_mps) {
    m.vn = static_cast<float>(*o.vn_mps);
    m.ve = static_cast<float>(*o.ve_mps);
  } else {
    ignore |= GPS_INPUT_IGNORE_FLAG_VEL_HORIZ;
  }
  if (o.vd_mps && o.vn_mps) m.vd = static_cast<float>(*o.vd_mps); else ignore |= GPS_INPUT_IGNORE_FLAG_VEL_VERT;
  if (o.speed_accuracy_mps) m.speed_accuracy = static_cast<float>(*o.speed_accuracy_mps);
  else ignore |= GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY;
  if (o.vert_accuracy_m) m.vert_accuracy = static_cast<float>(*o.vert_accuracy_m);
  else ignore |= GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY;
  m.ignore_flags = static_cast<uint16_t>(ignore);
  return m;
}

GpsInputLoop::GpsInputLoop(GpsInputConfig cfg, GpsProvider provider, GpsSink sink, ClockFn clock)
    : cfg_(cfg), provider_(std::move(provider)), sink_(std::move(sink)), clock_(std::move(clock)) {
  if (!(cfg_.rate_hz >= 5.0 && cfg_.rate_hz <= 10.0))
    throw std::invalid_argument("GPS_INPUT rate must be 5..10 Hz (got " + std::to_string(cfg_.rate_hz) +
                                "): ArduPilot marks a GPS unhealthy when its average interval exceeds 215 ms");
  if (!provider_ || !sink_) throw std::invalid_argument("GPS_INPUT loop needs a provider and a sink");
}

GpsInputLoop::~GpsInputLoop() { stop(); }

void GpsInputLoop::start() {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this] { run(); });
}

void GpsInputLoop::stop() {
  if (!running_.exchange(false)) return;
  { std::lock_guard lock(wait_mutex_); }
  wait_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void GpsInputLoop::record_gap(std::chrono::steady_clock::time_point sent_at) {
  if (last_sent_) {
    const auto us = std::chrono::duration_cast<std::chrono::microseconds>(sent_at - *last_sent_).count();
    const uint64_t gap_us = us > 0 ? static_cast<uint64_t>(us) : 0;
    const std::size_t bin = std::min<std::size_t>(gap_us / 1000, kGapBins - 1);
    gap_hist_[bin].fetch_add(1, std::memory_order_relaxed);
    gap_count_.fetch_add(1, std::memory_order_relaxed);
    if (gap_us > gap_max_us_.load(std::memory_order_relaxed)) gap_max_us_.store(gap_us, std::memory_order_relaxed);
    if (gap_us > 200'000) gaps_over_200ms_.fetch_add(1, std::memory_order_relaxed);
  }
  last_sent_ = sent_at;
}

void GpsInputLoop::tick() {
  ticks_.fetch_add(1, std::memory_order_relaxed);
  const TimeSample now = clock_();
  std::optional<GpsOutput> out;
  try {
    out = provider_(now);
  } catch (...) {
    // A provider bug must not kill the timer; the tick just sends nothing.
    provider_errors_.fetch_add(1, std::memory_order_relaxed);
  }
  if (!out) {
    no_estimate_.fetch_add(1, std::memory_order_relaxed);
    sending_.store(false, std::memory_order_relaxed);
    last_sent_.reset();  // a deliberate pause is not a jitter gap
    return;
  }
  GpsDrop why = validate(*out, cfg_);
  if (why == GpsDrop::kNone && !gps_time_from_unix_us(to_unix_us(now.wall), cfg_.leap_seconds)) why = GpsDrop::kClock;
  if (why != GpsDrop::kNone) {
    dropped_invalid_.fetch_add(1, std::memory_order_relaxed);
    dropped_by_reason_[static_cast<std::size_t>(why)].fetch_add(1, std::memory_order_relaxed);
    sending_.store(false, std::memory_order_relaxed);
    last_sent_.reset();
    return;
  }
  const mavlink::GpsInput msg = build_gps_input(*out, cfg_, now);
  bool ok = false;
  try {
    ok = sink_(msg);
  } catch (...) {
    ok = false;
  }
  if (!ok) {
    send_failed_.fetch_add(1, std::memory_order_relaxed);
    sending_.store(false, std::memory_order_relaxed);
    last_sent_.reset();  // an outage is counted here, not as timer jitter
    return;
  }
  sent_.fetch_add(1, std::memory_order_relaxed);
  sending_.store(true, std::memory_order_relaxed);
  record_gap(std::chrono::steady_clock::now());
}

void GpsInputLoop::run() {
  if (cfg_.realtime_priority > 0) {
    sched_param sp{};
    sp.sched_priority = cfg_.realtime_priority;
    realtime_.store(pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0);
  }
  using clock = std::chrono::steady_clock;
  const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / cfg_.rate_hz));
  // Absolute deadlines: the rate does not drift with the time each tick takes.
  auto next = clock::now() + period;
  while (running_.load(std::memory_order_relaxed)) {
    {
      std::unique_lock lock(wait_mutex_);
      if (wait_cv_.wait_until(lock, next, [this] { return !running_.load(); })) break;
    }
    tick();
    next += period;
    const auto now = clock::now();
    if (now > next) {
      // More than a period behind (machine suspended, starved): restart the grid, do not burst.
      late_ticks_.fetch_add(1, std::memory_order_relaxed);
      next = now + period;
    }
  }
}

GpsInputStats GpsInputLoop::stats() const {
  GpsInputStats s;
  s.ticks = ticks_.load();
  s.sent = sent_.load();
  s.no_estimate = no_estimate_.load();
  s.dropped_invalid = dropped_invalid_.load();
  for (std::size_t i = 0; i < s.dropped_by_reason.size(); ++i) s.dropped_by_reason[i] = dropped_by_reason_[i].load();
  s.send_failed = send_failed_.load();
  s.provider_errors = provider_errors_.load();
  s.late_ticks = late_ticks_.load();
  s.gaps_over_200ms = gaps_over_200ms_.load();
  s.gap_max_ms = static_cast<double>(gap_max_us_.load()) / 1000.0;
  s.realtime = realtime_.load();
  s.sending = sending_.load();
  std::array<uint32_t, kGapBins> h;
  uint64_t n = 0;
  for (std::size_t i = 0; i < kGapBins; ++i) n += (h[i] = gap_hist_[i].load(std::memory_order_relaxed));
  s.gap_count = n;
  auto quantile = [&](double q) {
    if (n == 0) return 0.0;
    const uint64_t rank = static_cast<uint64_t>(std::ceil(q * static_cast<double>(n)));
    uint64_t acc = 0;
    for (std::size_t i = 0; i < kGapBins; ++i) {
      acc += h[i];
      if (acc >= rank) return static_cast<double>(i) + 0.5;  // bin centre
    }
    return static_cast<double>(kGapBins - 1);
  };
  s.gap_p50_ms = quantile(0.50);
  s.gap_p99_ms = quantile(0.99);
  return s;
}

}  // namespace orthonav::fc
