// The service's one state machine (S1/S2): BOOT -> WAIT_FC -> INIT -> RUNNING <-> DEGRADED ->
// FAILSAFE, and back. Pure logic on what the service observed at a time the caller passes in; the
// service announces every transition (STATUSTEXT, log, status) and withholds GPS_INPUT in FAILSAFE.
#pragma once

#include <deque>
#include <optional>
#include <string>

namespace orthonav::service {

enum class LifeState { kBoot, kWaitFc, kInit, kRunning, kDegraded, kFailsafe };
const char* to_string(LifeState s);

// What the service saw, sampled on its navigation thread.
struct LifeInputs {
  double t_s = 0.0;
  bool autopilot_alive = false;
  bool initialized = false;       // the filter has a start position
  bool estimate_valid = false;    // the filter's output is valid (GPS_INPUT would be sent)
  std::string invalid_reason;     // why not, when not
  bool camera_expected = false;   // a camera is configured
  bool camera_ok = true;
  bool relocalizing = false;      // lost: searching the map around the prediction
  bool thermal_critical = false;  // S4: over 80 C, no map matching
  double sigma_h_m = 0.0;
  double drift_budget_m = 100.0;
};

struct LifeConfig {
  double failsafe_after_s = 10.0;  // S2: no valid estimate this long -> FAILSAFE
  double resume_after_s = 3.0;     // a valid estimate this long leaves FAILSAFE
  double degrade_hold_s = 2.0;     // camera loss, re-localization, drift: DEGRADED once they last this long
};

struct LifeTransition {
  double t_s = 0.0;
  LifeState from = LifeState::kBoot, to = LifeState::kBoot;
  std::string reason;
};

class Lifecycle {
 public:
  explicit Lifecycle(LifeConfig config = {}) : c_(config) {}
  // Returns the transition this update made, if any.
  std::optional<LifeTransition> update(const LifeInputs& in);
  LifeState state() const { return state_; }
  const std::string& reason() const { return reason_; }
  double since_s() const { return since_s_; }
  // FAILSAFE (and before RUNNING): the autopilot must not be fed; it dead-reckons on its own.
  bool gps_allowed() const { return state_ == LifeState::kRunning || state_ == LifeState::kDegraded; }
  const std::deque<LifeTransition>& history() const { return history_; }

 private:
  LifeConfig c_;
  LifeState state_ = LifeState::kBoot;
  std::string reason_ = "starting";
  double since_s_ = 0.0;
  double invalid_since_s_ = -1.0, valid_since_s_ = -1.0, soft_since_s_ = -1.0;
  std::deque<LifeTransition> history_;
};

}  // namespace orthonav::service
