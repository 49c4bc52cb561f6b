#include "vision/keyframe_policy.hpp"

#include <algorithm>

namespace orthonav::vision {

KeyframeDecision KeyframePolicy::decide(const KeyframeInputs& in) {
  KeyframeDecision d;
  if (in.thermal == ThermalLevel::kCritical) {
    // Above 80 C the pipeline runs VO + IMU only (S4).
    d.reason = "thermal_critical";
    return d;
  }
  const bool hot = in.thermal == ThermalLevel::kHot;
  int interval = std::max(1, o_.every_n_frames);
  if (in.thermal == ThermalLevel::kWarm) interval = std::max(interval, o_.warm_every_n);
  if (hot) interval = std::max(interval, o_.hot_every_n);
  std::string why = "periodic";
  const bool drift = in.horiz_sigma_m >= o_.drift_urgent_fraction * o_.drift_budget_m;
  if (in.relocalizing || in.vo_lost || drift) {
    interval = std::max(1, hot ? o_.urgent_hot_every_n : o_.urgent_every_n);
    why = in.relocalizing ? "relocalizing" : in.vo_lost ? "vo_lost" : "drift";
  }
  d.interval = interval;
  if (in.frame_index - last_ >= interval) {
    d.match = true;
    d.reason = why;
    prev_last_ = last_;
    last_ = in.frame_index;
  } else {
    d.reason = "wait";
  }
  return d;
}

void KeyframePolicy::cancel_last() { last_ = prev_last_; }

}  // namespace orthonav::vision
