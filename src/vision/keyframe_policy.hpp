// When to spend a satellite match on a frame: every N frames normally, every frame when the drift
// budget runs out, VO is lost or we are re-localizing, less often when hot. Pure and deterministic:
// the caller passes everything in (frame index, uncertainty, VO state, thermal level).
#pragma once

#include <cstdint>
#include <string>

namespace orthonav::vision {

// Thermal levels as the service's thermal reader maps temperatures (requirement S4).
enum class ThermalLevel { kNormal = 0, kWarm = 1, kHot = 2, kCritical = 3 };  // <70, 70-75, 75-80, >80 C

struct KeyframePolicyOptions {
  int every_n_frames = 5;
  int warm_every_n = 8;    // 70-75 C: every 5-10 frames
  int hot_every_n = 12;    // 75-80 C: every 10-15 frames
  double drift_budget_m = 100.0;        // horizontal uncertainty budget (E4)
  double drift_urgent_fraction = 0.7;   // at this fraction of the budget, match every frame
  int urgent_every_n = 1;               // while urgent (normal/warm)
  int urgent_hot_every_n = 3;           // while urgent but hot
};

struct KeyframeInputs {
  std::int64_t frame_index = 0;
  double horiz_sigma_m = 0.0;  // sqrt(sigma_n^2 + sigma_e^2) of the filter's position
  bool vo_lost = false;
  bool relocalizing = false;
  ThermalLevel thermal = ThermalLevel::kNormal;
};

struct KeyframeDecision {
  bool match = false;
  int interval = 0;    // the frame interval in force
  std::string reason;  // "periodic", "drift", "vo_lost", "relocalizing", "thermal_critical", "wait"
};

class KeyframePolicy {
 public:
  explicit KeyframePolicy(KeyframePolicyOptions o = {}) : o_(o) {}
  // Decides for this frame; a "match" decision counts as a keyframe from then on.
  KeyframeDecision decide(const KeyframeInputs& in);
  // The caller could not run the match (worker full): the next frame may try again.
  void cancel_last();
  void reset() { last_ = kNever; prev_last_ = kNever; }
  const KeyframePolicyOptions& options() const { return o_; }

 private:
  static constexpr std::int64_t kNever = INT64_MIN / 2;
  KeyframePolicyOptions o_;
  std::int64_t last_ = kNever, prev_last_ = kNever;
};

}  // namespace orthonav::vision
