// Reads the sensor datasheet the filter assumes (`--sensors FILE.yaml`, estimation/sensor_datasheet.hpp)
// from YAML. Every mistake is a ConfigFileError (FILE:LINE:COLUMN: what to change).
#pragma once

#include <string>

#include "estimation/sensor_datasheet.hpp"

namespace orthonav::config {

using estimation::SensorDatasheet;

// Reads `path` over `defaults`: keys the file does not give keep their default. Layout (units in
// the key names; data/sensors/mems_default.yaml lists every key with the built-in values):
//   imu:  accel_noise_density_mps2_per_rthz, gyro_noise_density_radps_per_rthz,
//         accel_bias_random_walk_mps2_per_rts, gyro_bias_random_walk_radps_per_rts,
//         accel_bias_initial_sigma_mps2, gyro_bias_initial_sigma_radps
//   ahrs: roll_pitch_sigma_deg, heading_bias_initial_sigma_deg, heading_bias_random_walk_deg_per_rts
//   baro: sigma_m
SensorDatasheet load_sensor_datasheet(const std::string& path, const SensorDatasheet& defaults = {});

}  // namespace orthonav::config
