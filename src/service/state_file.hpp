// Restart recovery (S3): the navigation state written atomically once a second (write, fsync,
// rename, fsync of the folder), and read back after a crash, kill -9 or reboot. A file that is
// stale, from another version, fails its checksum or holds impossible values is refused with the
// reason, never trusted.
#pragma once

#include <Eigen/Core>

#include <string>
#include <variant>

#include "geo/geo.hpp"

namespace orthonav::service {

struct SavedState {
  double wall_time_unix_s = 0.0;  // when written (CLOCK_REALTIME: the monotonic clock restarts with the computer)
  geo::LatLonAlt position;        // alt: MSL
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  double sigma_h_m = 0.0;         // DRMS, as horiz_accuracy
  double roll_rad = 0.0, pitch_rad = 0.0, yaw_rad = 0.0;
  Eigen::Vector3d accel_bias_mps2 = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_bias_radps = Eigen::Vector3d::Zero();
  double heading_offset_rad = 0.0, heading_offset_sigma_rad = 0.0;
  double vo_scale = 1.0, vo_scale_sigma = 0.0;  // VO's scale state (files without it: 1, the prior)
  // The camera's tilt off its mount (about body x, y), rad, and its larger 1-sigma (files without it: 0, the prior).
  Eigen::Vector2d camera_tilt_rad = Eigen::Vector2d::Zero();
  double camera_tilt_sigma_rad = 0.0;
  // The camera's exposure minus its frame stamps, s, and its 1-sigma (files without it: 0, the prior).
  double camera_time_offset_s = 0.0, camera_time_offset_sigma_s = 0.0;
  double since_last_fix_s = -1.0;  // -1: no satellite fix yet
  std::string source;              // what the estimate rested on ("sat", "vo", ...)
};

// Throws std::runtime_error naming the path and the cause (disk full, read-only folder).
void save_state(const std::string& path, const SavedState& s);

struct StateRefused {
  std::string reason;
};
// max_age_s: older files are refused (the aircraft has flown on without us).
std::variant<SavedState, StateRefused> load_state(const std::string& path, double now_unix_s, double max_age_s);

double unix_now_s();

}  // namespace orthonav::service
