// The sensor datasheet the filter assumes: IMU noise densities and bias behaviour, the autopilot's
// attitude and heading-bias accuracy, the baro's, and how well the nav camera's scale, mount and timing are known. The filter uses these values only, never what a
// flight's truth could teach it; another airframe or IMU needs another datasheet, not a rebuild
// (config/sensor_file.hpp reads one from YAML).
#pragma once

#include "estimation/eskf.hpp"

namespace orthonav::estimation {

struct SensorDatasheet {
  eskf::ImuNoise imu;
  eskf::HeadingBiasNoise heading_bias;
  double roll_pitch_sigma_rad = eskf::AttitudeAidConfig{}.sigma_roll_pitch_rad;
  double baro_sigma_m = eskf::AltitudeAidConfig{}.sigma_m;
  eskf::VoScaleNoise vo_scale;
  eskf::CameraTiltNoise camera_tilt;
  eskf::AhrsTiltNoise ahrs_tilt;
  eskf::CameraTimeNoise camera_time;
};

// Puts the datasheet into a filter configuration (the rest of it unchanged).
inline void apply(const SensorDatasheet& s, eskf::EskfConfig& e) {
  e.imu = s.imu;
  e.heading_bias = s.heading_bias;
  e.attitude.sigma_roll_pitch_rad = s.roll_pitch_sigma_rad;
  e.altitude.sigma_m = s.baro_sigma_m;
  e.vo_scale = s.vo_scale;
  e.camera_tilt = s.camera_tilt;
  e.ahrs_tilt = s.ahrs_tilt;
  e.camera_time = s.camera_time;
}

}  // namespace orthonav::estimation
