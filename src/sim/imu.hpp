// Inertial and autopilot-telemetry synthesis from a truth trajectory: the exact IMU that the
// strapdown step integrates back to the truth, a MEMS-grade noise model on top of it, barometric
// altitude and the attitude the autopilot reports (ATTITUDE) as they go into the replay dataset.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "dataset/dataset.hpp"
#include "sim/random.hpp"
#include "sim/trajectory.hpp"

namespace orthonav::sim {

// Sensor errors of a consumer MEMS IMU of the ICM-42688-P / BMI088 class, after the autopilot's
// factory/temperature calibration. Densities are one-sided white-noise spectral densities; a sample
// at rate f gets sigma = density * sqrt(f). Bias instability is modelled as a first-order
// Gauss-Markov process (steady-state sigma, correlation time), turn-on bias and scale-factor errors
// as constants drawn once per flight.
struct ImuNoiseModel {
  // Gyro rate noise (angle random walk): ICM-42688-P 0.0028, BMI088 0.014 deg/s/sqrt(Hz).
  double gyro_noise_density_radps_per_rthz = 0.005 * kDegToRad;
  // In-run bias instability ~5 deg/h, correlated over minutes.
  double gyro_bias_instability_radps = 5.0 / 3600.0 * kDegToRad;
  double gyro_bias_correlation_time_s = 300.0;
  // Residual turn-on bias after the autopilot's gyro calibration at boot.
  double gyro_turn_on_bias_sigma_radps = 0.05 * kDegToRad;
  double gyro_scale_factor_sigma = 0.001;  // 0.1 %
  // Accelerometer noise: ICM-42688-P 70, BMI088 ~175 ug/sqrt(Hz).
  double accel_noise_density_mps2_per_rthz = 100e-6 * kGravityMps2;
  // In-run bias instability ~0.1 mg.
  double accel_bias_instability_mps2 = 0.1e-3 * kGravityMps2;
  double accel_bias_correlation_time_s = 300.0;
  // Residual turn-on bias (offset left after calibration, temperature): 10 mg.
  double accel_turn_on_bias_sigma_mps2 = 10e-3 * kGravityMps2;
  double accel_scale_factor_sigma = 0.002;  // 0.2 %

  static ImuNoiseModel mems() { return {}; }
  // All errors zero: the exact IMU (tests).
  static ImuNoiseModel noiseless();
};

// The sensor-error realisation of one flight (kept so tests can compare against the model).
struct ImuErrors {
  Eigen::Vector3d gyro_turn_on_bias_radps = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_turn_on_bias_mps2 = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_scale = Eigen::Vector3d::Ones();
  Eigen::Vector3d accel_scale = Eigen::Vector3d::Ones();
};

// Noiseless IMU: sample k (at t_k) is held over [t_k, t_{k+1}]:
//   gyro_k  = quat_log(q_k^-1 q_{k+1}) / dt
//   accel_k = R(q_k)^T ((v_{k+1} - v_k) / dt - g_ned)
// One sample fewer than the trajectory has ticks.
std::vector<dataset::ImuSample> exact_imu(const Trajectory& trajectory);

// Adds the model's errors to an exact IMU sequence (uniform sample spacing assumed).
std::vector<dataset::ImuSample> add_imu_errors(const std::vector<dataset::ImuSample>& exact, const ImuNoiseModel& model,
                                               uint64_t seed, ImuErrors* realised = nullptr);

// The same errors one sample at a time (a live simulated autopilot); add_imu_errors is this over a
// whole sequence, so both give identical samples for the same seed.
class ImuErrorGenerator {
 public:
  // dt_s: the sample spacing. Throws SimError when it is not positive.
  ImuErrorGenerator(const ImuNoiseModel& model, uint64_t seed, double dt_s);
  ~ImuErrorGenerator();
  dataset::ImuSample apply(const dataset::ImuSample& exact);
  const ImuErrors& errors() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// What the autopilot reports beside each camera frame.
struct TelemetryNoiseModel {
  double baro_noise_sigma_m = 0.5;                  // white, per reading
  double baro_drift_random_walk_m_per_rts = 0.05;   // slow drift (weather, temperature): ~0.7 m in 3 min
  double roll_pitch_noise_sigma_rad = 0.3 * kDegToRad;
  double yaw_noise_sigma_rad = 1.0 * kDegToRad;
  double yaw_bias_turn_on_sigma_rad = 2.0 * kDegToRad;             // compass/EKF heading offset
  double yaw_bias_random_walk_rad_per_rts = 0.03 * kDegToRad;      // its slow wander
  std::optional<double> yaw_bias_turn_on_rad;                      // set: this offset instead of a drawn one
  // A real AHRS's roll/pitch error is mostly slow (acceleration in turns, vibration): a first-order
  // Gauss-Markov process per axis of this stationary sigma and correlation time, on its own random
  // stream (0: none, and every other draw is as without it).
  double roll_pitch_slow_sigma_rad = 0.0;
  double roll_pitch_slow_tau_s = 30.0;

  static TelemetryNoiseModel noiseless() {
    return {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, std::nullopt, 0.0, 30.0};
  }
};

struct AutopilotReport {
  double alt_m = 0.0;  // barometric altitude, same reference as the truth altitude
  double roll_deg = 0.0, pitch_deg = 0.0, yaw_deg = 0.0;  // yaw in (-180, 180] as geo::euler_from_quat
};

// Sequential generator: call report() with non-decreasing times.
class TelemetrySynth {
 public:
  TelemetrySynth(const TelemetryNoiseModel& model, uint64_t seed);
  AutopilotReport report(double t_s, double truth_alt_m, const Eigen::Quaterniond& q_body_to_ned);

 private:
  TelemetryNoiseModel model_;
  Rng rng_;
  Rng slow_rng_;
  double last_t_s_ = 0.0;
  double baro_drift_m_ = 0.0;
  double yaw_bias_rad_ = 0.0;
  double slow_roll_rad_ = 0.0, slow_pitch_rad_ = 0.0;
};

}  // namespace orthonav::sim
