#include "service/lifecycle.hpp"

#include <cstdio>

namespace orthonav::service {

const char* to_string(LifeState s) {
  switch (s) {
    case LifeState::kBoot: return "BOOT";
    case LifeState::kWaitFc: return "WAIT_FC";
    case LifeState::kInit: return "INIT";
    case LifeState::kRunning: return "RUNNING";
    case LifeState::kDegraded: return "DEGRADED";
    case LifeState::kFailsafe: return "FAILSAFE";
  }
  return "?";
}

std::optional<LifeTransition> Lifecycle::update(const LifeInputs& in) {
  // Track how long the estimate has been valid / invalid, for FAILSAFE's entry and exit.
  if (in.initialized && in.estimate_valid) {
    invalid_since_s_ = -1.0;
    if (valid_since_s_ < 0) valid_since_s_ = in.t_s;
  } else {
    valid_since_s_ = -1.0;
    if (invalid_since_s_ < 0) invalid_since_s_ = in.t_s;
  }
  LifeState next = state_;
  std::string why = reason_;
  if (!in.autopilot_alive) {
    next = LifeState::kWaitFc;
    if (state_ == LifeState::kBoot) why = "waiting for the autopilot's heartbeat";
    else if (state_ != LifeState::kWaitFc) why = "autopilot link lost";
  } else if (!in.initialized) {
    next = LifeState::kInit;
    why = "waiting for a start position (GPS fix, --init, saved state or a hint)";
  } else if (state_ == LifeState::kFailsafe) {
    // Stay until the estimate has been valid for a while: a filter that just recovered is not
    // handed to the autopilot on its first good sample.
    if (valid_since_s_ >= 0 && in.t_s - valid_since_s_ >= c_.resume_after_s) {
      next = LifeState::kDegraded;
      why = "estimate valid again";
    }
  } else if (!in.estimate_valid) {
    const double invalid_for = invalid_since_s_ < 0 ? 0.0 : in.t_s - invalid_since_s_;
    if (state_ == LifeState::kInit) {
      why = "initialised, estimate not valid yet (" + in.invalid_reason + ")";
    } else if (invalid_for >= c_.failsafe_after_s) {
      next = LifeState::kFailsafe;
      char buf[160];
      std::snprintf(buf, sizeof buf, "no valid estimate for %.0f s (%s)", invalid_for, in.invalid_reason.c_str());
      why = buf;
    } else {
      next = LifeState::kDegraded;
      why = "estimate invalid (" + in.invalid_reason + ")";
    }
  } else {
    std::string degraded;
    if (in.camera_expected && !in.camera_ok) degraded = "camera lost: IMU only";
    else if (in.thermal_critical) degraded = "thermal: over 80 C, VO + IMU only";
    else if (in.relocalizing) degraded = "re-localizing";
    else if (in.sigma_h_m > in.drift_budget_m) degraded = "drift budget exceeded";
    if (degraded.empty()) soft_since_s_ = -1.0;
    else if (soft_since_s_ < 0) soft_since_s_ = in.t_s;
    // A short re-localization search is normal flight: only a lasting one is announced.
    if (!degraded.empty() && (state_ == LifeState::kDegraded || in.t_s - soft_since_s_ >= c_.degrade_hold_s)) {
      next = LifeState::kDegraded;
      why = degraded;
    } else if (degraded.empty() || state_ != LifeState::kDegraded) {
      next = LifeState::kRunning;
      why = "navigating";
    }
  }
  if (next == state_ && why == reason_) return std::nullopt;
  if (next == state_) {  // same state, new reason: not a transition, but the status says why
    reason_ = why;
    return std::nullopt;
  }
  LifeTransition t{in.t_s, state_, next, why};
  state_ = next;
  reason_ = why;
  since_s_ = in.t_s;
  history_.push_back(t);
  if (history_.size() > 64) history_.pop_front();
  return t;
}

}  // namespace orthonav::service
