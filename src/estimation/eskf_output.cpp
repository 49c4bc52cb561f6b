#include "estimation/eskf_output.hpp"

#include <algorithm>
#include <cmath>

#include "estimation/strapdown.hpp"
#include "geo/attitude.hpp"

namespace orthonav::estimation::eskf {

const char* to_string(Confidence c) {
  switch (c) {
    case Confidence::kNone: return "NONE";
    case Confidence::kHigh: return "HIGH";
    case Confidence::kMedium: return "MEDIUM";
    case Confidence::kLow: return "LOW";
    case Confidence::kVeryLow: return "VERY_LOW";
    case Confidence::kManual: return "MANUAL";
  }
  return "?";
}

const char* to_string(InvalidReason r) {
  switch (r) {
    case InvalidReason::kNone: return "none";
    case InvalidReason::kNotInitialized: return "not_initialized";
    case InvalidReason::kStaleInput: return "stale_input";
    case InvalidReason::kSigmaTooLarge: return "sigma_too_large";
    case InvalidReason::kNumerical: return "numerical";
  }
  return "?";
}

namespace {

bool hint_is_anchor(const AnchorTimes& a) {
  return a.hint_fused_s != kNever && a.hint_fused_s > std::max(a.sat_fused_s, a.startup_s);
}

bool vo_running(const AnchorTimes& a, double t_s, const ConfidenceConfig& c) {
  return a.vo_active && t_s - a.vo_fused_s <= c.vo_recent_s;
}

Confidence worse(Confidence a, Confidence b) {
  return static_cast<uint8_t>(a) >= static_cast<uint8_t>(b) ? a : b;  // HIGH(1) .. VERY_LOW(4)
}

}  // namespace

Confidence decide_confidence(const AnchorTimes& a, double sigma_h_m, double t_s, const ConfidenceConfig& c) {
  if (!std::isfinite(sigma_h_m)) return Confidence::kVeryLow;
  if (hint_is_anchor(a)) return sigma_h_m <= c.manual_max_sigma_m ? Confidence::kManual : Confidence::kVeryLow;
  // What anchors the estimate (E5's source rules)...
  const double last_absolute = std::max(a.sat_fused_s, a.startup_s);
  const bool vo = vo_running(a, t_s, c);
  Confidence by_source = Confidence::kVeryLow;  // IMU only
  if (t_s - last_absolute <= c.sat_recent_s) {
    by_source = Confidence::kHigh;
  } else if (vo && t_s - last_absolute <= c.anchor_recent_s) {
    by_source = Confidence::kMedium;
  } else if (vo) {
    by_source = Confidence::kLow;
  }
  if (a.matching_throttled) by_source = worse(by_source, Confidence::kLow);
  // ...capped by what the covariance says, so the fields sent never claim more than sigma_h.
  Confidence by_sigma = Confidence::kVeryLow;
  if (sigma_h_m <= c.high_max_sigma_m) {
    by_sigma = Confidence::kHigh;
  } else if (sigma_h_m <= c.medium_max_sigma_m) {
    by_sigma = Confidence::kMedium;
  } else if (sigma_h_m <= c.low_max_sigma_m) {
    by_sigma = Confidence::kLow;
  }
  return worse(by_source, by_sigma);
}

void gps_fields_for(Confidence c, int* fix_type, int* satellites_visible) {
  // E5. ArduPilot: fix_type >= 3 is used by EKF3, >= 6 satellites keeps the reported accuracy's
  // weight (5 satellites: x1.4^2 noise, <= 4: x2^2), fix 0/1 hands over to its GPS failsafe.
  int fix = 1, sats = 0;
  switch (c) {
    case Confidence::kHigh: fix = 3; sats = 12; break;
    case Confidence::kMedium: fix = 3; sats = 8; break;
    case Confidence::kLow: fix = 2; sats = 4; break;
    case Confidence::kVeryLow: fix = 1; sats = 1; break;
    case Confidence::kManual: fix = 3; sats = 6; break;
    case Confidence::kNone: fix = 1; sats = 0; break;
  }
  if (fix_type) *fix_type = fix;
  if (satellites_visible) *satellites_visible = sats;
}

const char* source_label(const AnchorTimes& a, double t_s, const ConfidenceConfig& c) {
  if (hint_is_anchor(a)) return "hint";
  if (t_s - a.sat_fused_s <= c.sat_recent_s) return "sat";
  if (vo_running(a, t_s, c)) return "vo";
  if (a.sat_fused_s == kNever && t_s - a.startup_s <= c.sat_recent_s) return "init";
  return "dr";
}

GpsOutputSnapshot make_gps_output(const PublishedState& s, double t_s, const OutputConfig& config,
                                  const geo::LocalFrame& frame) {
  GpsOutputSnapshot o;
  o.t_s = t_s;
  if (!s.initialized || !std::isfinite(t_s)) {
    o.invalid_reason = InvalidReason::kNotInitialized;
    return o;
  }
  NominalState x = s.x;
  Eigen::Matrix<double, 6, 6> p = s.p_pv;
  const double dt = t_s - s.t_s;
  if (dt > 0.0) {
    const double dt_imu = std::min(dt, config.max_extrapolation_s);
    if (s.has_imu) {
      // The same mechanisation as the filter, on the latest bias-corrected sample.
      NavState n{x.p_ned_m, x.v_ned_mps, x.q_body_to_ned};
      n = strapdown_step(n, s.gyro_radps - x.b_gyro_radps, s.accel_mps2 - x.b_accel_mps2, dt_imu);
      x.p_ned_m = n.p_ned_m;
      x.v_ned_mps = n.v_ned_mps;
      x.q_body_to_ned = n.q_body_to_ned;
    } else {
      x.p_ned_m += x.v_ned_mps * dt_imu;
    }
    x.p_ned_m += x.v_ned_mps * (dt - dt_imu);
    // [p; v] covariance grown over dt: Phi = [I dt I; 0 I], white acceleration noise.
    Eigen::Matrix<double, 6, 6> phi = Eigen::Matrix<double, 6, 6>::Identity();
    phi.topRightCorner<3, 3>() = dt * Eigen::Matrix3d::Identity();
    p = phi * p * phi.transpose();
    const double qa = s.accel_noise_density * s.accel_noise_density;
    p.topLeftCorner<3, 3>().diagonal().array() += qa * dt * dt * dt / 3.0;
    p.topRightCorner<3, 3>().diagonal().array() += qa * dt * dt / 2.0;
    p.bottomLeftCorner<3, 3>().diagonal().array() += qa * dt * dt / 2.0;
    p.bottomRightCorner<3, 3>().diagonal().array() += qa * dt;
  } else if (dt < 0.0) {
    x.p_ned_m += x.v_ned_mps * dt;  // a request slightly in the past: constant velocity back
  }

  const double sigma_h = std::sqrt(std::max(0.0, p(0, 0) + p(1, 1)));
  const double sigma_d = std::sqrt(std::max(0.0, p(2, 2)));
  const double sigma_vh = std::sqrt(std::max(0.0, p(3, 3) + p(4, 4)));
  o.sigma_h_m = sigma_h;
  const double ref2 = s.anchors.sat_fused_s != kNever ? 2.0 * config.reference_sigma_m * config.reference_sigma_m : 0.0;
  o.horiz_accuracy_m = config.horiz_accuracy_scale * std::sqrt(sigma_h * sigma_h + ref2);
  o.vert_accuracy_m = config.vert_accuracy_scale * sigma_d;
  o.speed_accuracy_mps = sigma_vh;
  o.v_ned_mps = x.v_ned_mps;
  o.yaw_rad = geo::euler_from_quat(x.q_body_to_ned).yaw;
  o.drift_fraction = config.drift_budget_m > 0.0 ? sigma_h / config.drift_budget_m : 0.0;
  o.force_matching = s.force_matching || o.drift_fraction >= config.drift_warn_fraction;
  o.hdop = std::clamp(o.horiz_accuracy_m / config.hdop_reference_m, 0.01, 99.99);
  o.vdop = std::clamp(o.vert_accuracy_m / config.hdop_reference_m, 0.01, 99.99);

  const bool finite = x.p_ned_m.allFinite() && x.v_ned_mps.allFinite() && std::isfinite(sigma_h) &&
                      std::isfinite(sigma_d) && std::isfinite(sigma_vh);
  if (!finite || !s.numerical_ok) {
    o.invalid_reason = InvalidReason::kNumerical;
    return o;
  }
  o.position = frame.from_ned(x.p_ned_m);
  o.source = source_label(s.anchors, t_s, config.confidence);
  if (t_s - s.t_last_input_s > config.max_input_age_s) {
    o.invalid_reason = InvalidReason::kStaleInput;
  } else if (sigma_h > config.invalid_sigma_m) {
    o.invalid_reason = InvalidReason::kSigmaTooLarge;
  } else {
    o.invalid_reason = InvalidReason::kNone;
    o.valid = true;
  }
  o.confidence = o.valid ? decide_confidence(s.anchors, sigma_h, t_s, config.confidence) : Confidence::kNone;
  gps_fields_for(o.confidence, &o.fix_type, &o.satellites_visible);
  return o;
}

}  // namespace orthonav::estimation::eskf
