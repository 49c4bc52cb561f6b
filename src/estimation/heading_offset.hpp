// The autopilot's heading offset (its yaw minus true yaw: compass/AHRS error without GPS), estimated
// from the satellite matcher, which measures each keyframe's yaw error directly (the rotation left
// between the orthorectified frame and the map). A scalar Kalman filter on a random-walk offset; VO
// and the matcher then use the corrected heading, so VO stops drifting sideways with the offset.
// Pure: times passed in.
#pragma once

#include <cstdint>

namespace orthonav::estimation {

struct HeadingOffsetConfig {
  double initial_sigma_rad = 0.035;          // 2 deg: a compass-based heading before any fix
  double random_walk_rad_per_rts = 0.0017;   // 0.1 deg/sqrt(s): the offset wanders slowly
  double white_sigma_rad = 0.0175;           // 1 deg: the per-frame yaw noise the offset does not explain
  double gate_sigmas = 4.0;                  // measurements further off are ignored (wrong fix)
  double max_abs_rad = 0.26;                 // 15 deg: never correct by more than this
};

class HeadingOffsetEstimator {
 public:
  explicit HeadingOffsetEstimator(HeadingOffsetConfig config = {});

  // One keyframe's measured yaw error (autopilot yaw minus true yaw, rad) with its 1-sigma, at t_s.
  // Returns false when gated out or invalid.
  bool update(double t_s, double yaw_error_rad, double sigma_rad);

  // Estimated offset (subtract from the autopilot yaw) and its 1-sigma, predicted to t_s.
  double offset_rad() const { return offset_rad_; }
  // Restart recovery: start from an offset a previous run estimated, with its sigma then.
  void restore(double t_s, double offset_rad, double sigma_rad);
  double sigma_rad(double t_s) const;
  int updates() const { return updates_; }
  int rejected() const { return rejected_; }

 private:
  double sigma_rad_sq(double t_s) const { const double s = sigma_rad(t_s); return s * s; }
  HeadingOffsetConfig c_;
  double offset_rad_ = 0.0;
  double var_ = 0.0;
  double t_s_ = 0.0;
  bool have_time_ = false;
  int updates_ = 0, rejected_ = 0;
};

}  // namespace orthonav::estimation
