// The filter-level estimator interface: timestamped sensor inputs in, the estimate valid at a
// requested time out. Time is always passed in (t_s on the flight's clock), so a recorded flight
// replays bit for bit. No image type here: what vision measures reaches a filter as measurements
// (eskf_estimator.hpp); the pipeline that owns the images has its own interface (pipeline/navigator.hpp).
#pragma once

#include <optional>
#include <string>

#include <Eigen/Core>

#include "geo/geo.hpp"

namespace orthonav::estimation {

struct ImuInput {
  double t_s = 0.0;
  Eigen::Vector3d gyro_radps = Eigen::Vector3d::Zero();  // body FRD
  Eigen::Vector3d accel_mps2 = Eigen::Vector3d::Zero();  // specific force, body FRD
};

// Attitude as the autopilot's AHRS reports it (3-2-1 Euler).
struct AttitudeInput {
  double t_s = 0.0;
  double roll_rad = 0.0, pitch_rad = 0.0, yaw_rad = 0.0;
};

struct AltitudeInput {
  double t_s = 0.0;
  double alt_m = 0.0;  // same reference as the initial fix
};

struct InitialFix {
  double t_s = 0.0;
  geo::LatLonAlt position;
  double sigma_h_m = 5.0;
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  double sigma_v_mps = 1.0;
  // Restart recovery (S3): IMU biases a previous run estimated. The filter starts from them with
  // its usual initial bias uncertainty: a saved value is a good prior, not a measurement.
  std::optional<Eigen::Vector3d> accel_bias_mps2, gyro_bias_radps;
  // ...and the autopilot heading bias (its yaw minus true yaw) with its 1-sigma then, rad.
  std::optional<double> ahrs_yaw_bias_rad, ahrs_yaw_bias_sigma_rad;
  // ...and VO's scale (measured displacement over true) with its 1-sigma then.
  std::optional<double> vo_scale, vo_scale_sigma;
  // ...and the camera's tilt off its mount (about body x, y) with its 1-sigma per axis then, rad.
  std::optional<Eigen::Vector2d> camera_tilt_rad;
  std::optional<double> camera_tilt_sigma_rad;
  // ...and the camera's exposure time minus its frame stamps with its 1-sigma then, s.
  std::optional<double> camera_time_offset_s, camera_time_offset_sigma_s;
};

struct NavEstimate {
  double t_s = 0.0;
  bool valid = false;            // false: nothing trustworthy to send (GPS_INPUT stops)
  geo::LatLonAlt position;
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  double horiz_sigma_m = 0.0;    // 1-sigma per horizontal axis, combined: sqrt(sx^2 + sy^2)
  std::string source;            // "init", "dr", "vo", "sat", "hint"
};

class Estimator {
 public:
  virtual ~Estimator() = default;
  virtual std::string name() const = 0;
  virtual void initialize(const InitialFix& fix) = 0;
  virtual void on_imu(const ImuInput& imu) = 0;
  virtual void on_attitude(const AttitudeInput& att) = 0;
  virtual void on_altitude(const AltitudeInput& alt) = 0;
  // A camera frame was taken at t_s: the start of the next VO interval (a filter clones its position).
  virtual void on_camera_frame(double t_s) = 0;
  // The state extrapolated to t_s (>= the last input time).
  virtual NavEstimate estimate_at(double t_s) const = 0;
};

}  // namespace orthonav::estimation
