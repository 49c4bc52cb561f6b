// Maps the autopilot's time-since-boot stamps onto our monotonic clock. Each message gives
// offset >= (arrival - boot time), larger by its transport delay; the smallest value over a
// sliding window (two 10 s buckets) is the delay-free offset, immune to jitter spikes and able to
// follow slow clock drift. A boot time that jumps backwards means the autopilot rebooted: reset.
#pragma once

#include <cstdint>
#include <optional>

namespace orthonav::fc {

class BootClockOffset {
 public:
  explicit BootClockOffset(double window_s = 10.0) : window_s_(window_s) {}

  // Returns true when this sample reset the estimate (reboot detected).
  bool add(double boot_s, double arrival_t_s);
  std::optional<double> offset_s() const;
  std::optional<double> to_local_t_s(double boot_s) const;
  uint64_t resets() const { return resets_; }

 private:
  double window_s_;
  bool have_ = false;
  double cur_min_ = 0.0, prev_min_ = 0.0;
  bool have_prev_ = false;
  double cur_start_t_s_ = 0.0;
  double last_boot_s_ = 0.0;
  uint64_t resets_ = 0;
};

}  // namespace orthonav::fc
