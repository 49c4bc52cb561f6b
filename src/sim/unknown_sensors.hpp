// Sensor errors drawn per flight from documented ranges and never told to the estimator, which keeps
// its datasheet values (issue #11 item 4): how far the IMU and autopilot are from their nominal noise,
// the camera's focal length and residual distortion after calibration, the camera-IMU time offset,
// exposure-time jitter and the exposure (motion blur). Pure: drawn from a seed.
#pragma once

#include <cstdint>
#include <string>

#include <Eigen/Geometry>

#include "geo/attitude.hpp"

namespace orthonav::sim {

struct UnknownSensors {
  double imu_noise_scale = 1.0;         // on every IMU noise density, bias instability and turn-on bias: U[0.7, 1.6]
  double ahrs_heading_scale = 1.0;      // on the AHRS heading offset and its wander: U[0.5, 2]
  double baro_drift_scale = 1.0;        // on the baro drift random walk: U[0.5, 3]
  double focal_scale = 1.0;             // true focal length / calibrated: U[0.98, 1.02]
  double k1_delta = 0.0, k2_delta = 0.0;  // residual radial distortion: N(0, 0.01), N(0, 0.004)
  double time_offset_s = 0.0;           // exposure after the frame's timestamp: U[0, 0.080] s
  double exposure_jitter_sigma_s = 0.0; // per-frame exposure-time jitter: U[0, 0.008] s (sigma)
  double exposure_s = 0.003;            // shutter time (motion blur): U[0.002, 0.012] s

  static UnknownSensors draw(uint64_t seed);
  std::string describe() const;
};

// The slow attitude errors of a real installation, on their own knob (`simulate --attitude-error-deg A`):
// the camera mounted off the IMU's axes by N(0, A) per axis (a boresight left after a rough calibration),
// and the autopilot's roll/pitch off by a slow error of sigma A (TelemetryNoiseModel's Gauss-Markov
// process), which the filter fuses as if it were white. Neither is told to the estimator.
struct AttitudeErrors {
  double sigma_rad = 0.0;
  geo::EulerRad mount_error{0.0, 0.0, 0.0};  // true camera body axes relative to the IMU's

  static AttitudeErrors draw(double sigma_deg, uint64_t seed);
  // q_body_to_ned * q_mount_error() is the attitude the camera is mounted on (the nominal nadir mount on top).
  Eigen::Quaterniond q_mount_error() const;
  std::string describe() const;
};

}  // namespace orthonav::sim
