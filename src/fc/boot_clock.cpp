#include "fc/boot_clock.hpp"

#include <algorithm>
#include <cmath>

namespace orthonav::fc {

bool BootClockOffset::add(double boot_s, double arrival_t_s) {
  if (!std::isfinite(boot_s) || !std::isfinite(arrival_t_s)) return false;
  const double o = arrival_t_s - boot_s;
  bool reset = false;
  if (have_ && boot_s + 1.0 < last_boot_s_) {
    // Boot time went backwards by more than message reordering could explain: a reboot.
    have_ = false;
    ++resets_;
    reset = true;
  }
  last_boot_s_ = have_ ? std::max(last_boot_s_, boot_s) : boot_s;
  if (!have_) {
    have_ = true;
    have_prev_ = false;
    cur_min_ = o;
    cur_start_t_s_ = arrival_t_s;
    return reset;
  }
  if (arrival_t_s - cur_start_t_s_ >= window_s_) {
    prev_min_ = cur_min_;
    have_prev_ = true;
    cur_min_ = o;
    cur_start_t_s_ = arrival_t_s;
  } else {
    cur_min_ = std::min(cur_min_, o);
  }
  return reset;
}

std::optional<double> BootClockOffset::offset_s() const {
  if (!have_) return std::nullopt;
  return have_prev_ ? std::min(cur_min_, prev_min_) : cur_min_;
}

std::optional<double> BootClockOffset::to_local_t_s(double boot_s) const {
  const auto o = offset_s();
  if (!o) return std::nullopt;
  return boot_s + *o;
}

}  // namespace orthonav::fc
