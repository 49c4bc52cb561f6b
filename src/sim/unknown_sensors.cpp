#include "sim/unknown_sensors.hpp"

#include <iomanip>
#include <sstream>

#include "sim/random.hpp"

namespace orthonav::sim {

UnknownSensors UnknownSensors::draw(uint64_t seed) {
  Rng rng(seed);
  UnknownSensors u;
  u.imu_noise_scale = rng.uniform(0.7, 1.6);
  u.ahrs_heading_scale = rng.uniform(0.5, 2.0);
  u.baro_drift_scale = rng.uniform(0.5, 3.0);
  u.focal_scale = rng.uniform(0.98, 1.02);
  u.k1_delta = 0.01 * rng.normal();
  u.k2_delta = 0.004 * rng.normal();
  u.time_offset_s = rng.uniform(0.0, 0.080);
  u.exposure_jitter_sigma_s = rng.uniform(0.0, 0.008);
  u.exposure_s = rng.uniform(0.002, 0.012);
  return u;
}

std::string UnknownSensors::describe() const {
  std::ostringstream s;
  s << std::fixed << std::setprecision(3) << "IMU noise x" << imu_noise_scale << ", AHRS heading error x"
    << ahrs_heading_scale << ", baro drift x" << baro_drift_scale << ", focal length x" << focal_scale
    << std::setprecision(4) << ", distortion k1 " << std::showpos << k1_delta << " k2 " << k2_delta << std::noshowpos
    << std::setprecision(1) << ", camera " << 1000.0 * time_offset_s << " ms after its timestamp (jitter "
    << 1000.0 * exposure_jitter_sigma_s << " ms), exposure " << 1000.0 * exposure_s << " ms";
  return s.str();
}

AttitudeErrors AttitudeErrors::draw(double sigma_deg, uint64_t seed) {
  Rng rng(seed);
  AttitudeErrors a;
  a.sigma_rad = geo::deg2rad(sigma_deg);
  a.mount_error = {a.sigma_rad * rng.normal(), a.sigma_rad * rng.normal(), a.sigma_rad * rng.normal()};
  return a;
}

Eigen::Quaterniond AttitudeErrors::q_mount_error() const { return geo::quat_from_euler(mount_error); }

std::string AttitudeErrors::describe() const {
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << "camera mounted off the IMU by roll " << std::showpos
    << geo::rad2deg(mount_error.roll) << " pitch " << geo::rad2deg(mount_error.pitch) << " yaw "
    << geo::rad2deg(mount_error.yaw) << std::noshowpos << " deg, autopilot roll/pitch slow error sigma "
    << geo::rad2deg(sigma_rad) << " deg";
  return s.str();
}

}  // namespace orthonav::sim
