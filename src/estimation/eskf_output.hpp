// What the filter tells the aircraft: the GPS_INPUT fields (position, velocity, accuracies,
// fix_type, satellites_visible), confidence by MISSION.md E5, the drift budget and the first-class
// "no valid estimate". Pure functions of a small published state, so the output predictor can
// evaluate them at any requested time on any thread.
//
// Sigma convention (stated, tested): horiz_accuracy_m = k * sigma_h with
// sigma_h = sqrt(P_nn + P_ee) (2-D DRMS) and k = horiz_accuracy_scale (default 1). For a Gaussian
// 2-D error, P(error <= sigma_h) = 1 - exp(-1) = 63.2 % when circular (up to 68.3 % when very
// elongated) and P(error <= 2 sigma_h) = 98.2 % (95.4 % elongated). vert_accuracy_m =
// sqrt(P_dd) (1 sigma, 68.3 %); speed_accuracy_mps = sqrt(P_vn + P_ve) (horizontal DRMS).
#pragma once

#include <cstdint>

#include <Eigen/Core>

#include "estimation/aid_source.hpp"
#include "estimation/eskf_state.hpp"
#include "geo/geo.hpp"

namespace orthonav::estimation::eskf {

enum class Confidence : uint8_t { kNone = 0, kHigh = 1, kMedium = 2, kLow = 3, kVeryLow = 4, kManual = 5 };
const char* to_string(Confidence c);

enum class InvalidReason : uint8_t {
  kNone,
  kNotInitialized,
  kStaleInput,     // no IMU/measurement for OutputConfig::max_input_age_s
  kSigmaTooLarge,  // sigma_h beyond OutputConfig::invalid_sigma_m
  kNumerical,      // non-finite state or covariance (the filter repairs itself; output withheld)
};
const char* to_string(InvalidReason r);

struct ConfidenceConfig {
  // sigma_h bands (E5): HIGH 10-20 m, MEDIUM 20-50 m, LOW 50-100 m, VERY_LOW 100-500 m.
  double high_max_sigma_m = 20.0;
  double medium_max_sigma_m = 50.0;
  double low_max_sigma_m = 100.0;
  double manual_max_sigma_m = 300.0;  // MANUAL while the hint is the anchor and sigma_h below this
  double sat_recent_s = 10.0;         // "satellite-anchored": a fix fused this recently
  double anchor_recent_s = 60.0;      // "recent anchor" for MEDIUM
  double vo_recent_s = 2.0;           // VO counts as running if fused this recently
};

struct OutputConfig {
  double drift_budget_m = 100.0;        // E4: sigma_h budget
  double drift_warn_fraction = 0.8;     // force satellite matching at 80 % of the budget...
  double drift_clear_fraction = 0.7;    // ...until back under 70 % (hysteresis)
  double invalid_sigma_m = 500.0;       // beyond: no valid estimate
  double max_input_age_s = 2.0;         // no input for this long: no valid estimate
  double max_extrapolation_s = 1.0;     // the predictor integrates the last IMU at most this long
  double horiz_accuracy_scale = 1.0;    // k in horiz_accuracy = k * sigma_h
  // Per-axis error of the absolute reference the fixes are registered to (the map's georeference):
  // correlated over the flight, so no number of fixes averages it out and P does not hold it. Once a
  // satellite fix has been fused, horiz_accuracy = k * sqrt(sigma_h^2 + 2 reference_sigma^2) (a
  // consider term, output only; sigma_h, the drift budget and the gates keep the filter's own).
  double reference_sigma_m = 0.0;
  double vert_accuracy_scale = 1.0;
  double hdop_reference_m = 5.0;        // hdop = horiz_accuracy / this (ArduPilot needs some hdop)
  ConfidenceConfig confidence;
};

// Times the confidence rules look at (kNever when it never happened).
struct AnchorTimes {
  double startup_s = kNever;
  double sat_fused_s = kNever;
  double vo_fused_s = kNever;
  double hint_fused_s = kNever;
  bool vo_active = false;          // VO aid source in its Active state
  bool matching_throttled = false; // thermal throttling (S4): at best LOW
};

// E5 mapping; MANUAL while an operator hint is the latest absolute anchor.
Confidence decide_confidence(const AnchorTimes& a, double sigma_h_m, double t_s, const ConfidenceConfig& c);
void gps_fields_for(Confidence c, int* fix_type, int* satellites_visible);
const char* source_label(const AnchorTimes& a, double t_s, const ConfidenceConfig& c);

// Everything the GPS_INPUT loop needs, at one time.
struct GpsOutputSnapshot {
  double t_s = 0.0;
  bool valid = false;
  InvalidReason invalid_reason = InvalidReason::kNotInitialized;
  geo::LatLonAlt position;             // alt in the reference of the start-up fix
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  double yaw_rad = 0.0;                // informational; GPS_INPUT yaw should stay 0 ("not available")
  double horiz_accuracy_m = 0.0;       // k * sigma_h (see the convention above; + the reference term)
  double vert_accuracy_m = 0.0;
  double speed_accuracy_mps = 0.0;
  double hdop = 99.99, vdop = 99.99;
  int fix_type = 1;                    // GPS_FIX_TYPE: 1 no fix, 2 2D, 3 3D
  int satellites_visible = 0;
  Confidence confidence = Confidence::kNone;
  const char* source = "none";         // "init", "dr", "vo", "sat", "hint"
  double sigma_h_m = 0.0;              // 1 x DRMS regardless of k
  double drift_fraction = 0.0;         // sigma_h / drift budget
  bool force_matching = false;         // drift budget nearly spent: match every frame (E4)
};

// The small state the predictor extrapolates (published by the filter after each step).
struct PublishedState {
  bool initialized = false;
  bool numerical_ok = true;
  double t_s = 0.0;               // filter epoch
  double t_last_input_s = kNever;
  NominalState x;
  bool has_imu = false;           // last IMU sample usable for extrapolation
  Eigen::Vector3d gyro_radps = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_mps2 = Eigen::Vector3d::Zero();
  Eigen::Matrix<double, 6, 6> p_pv = Eigen::Matrix<double, 6, 6>::Zero();  // [p; v] covariance
  double accel_noise_density = 0.0;
  AnchorTimes anchors;
  bool force_matching = false;
  geo::LatLonAlt origin;
};

// Extrapolates `s` to t_s (strapdown on the last bias-corrected IMU sample for up to
// max_extrapolation_s, then constant velocity; covariance grown with the velocity uncertainty and
// accelerometer noise) and fills the snapshot. `frame` converts NED to WGS84.
GpsOutputSnapshot make_gps_output(const PublishedState& s, double t_s, const OutputConfig& config,
                                  const geo::LocalFrame& frame);

}  // namespace orthonav::estimation::eskf
