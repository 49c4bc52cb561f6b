#include "config/sensor_file.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <functional>
#include <map>
#include <numbers>

#include "config/yaml_file.hpp"

namespace orthonav::config {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// One key: where it goes, its unit factor into the filter's SI value, and the range a real sensor
// of this kind can have (a value outside is a typo or a unit mistake, not a sensor).
struct Key {
  std::function<double&(SensorDatasheet&)> field;
  double to_si = 1.0;
  double min = 0.0, max = 0.0;
};

using Section = std::map<std::string, Key>;

const std::map<std::string, Section>& layout() {
  static const std::map<std::string, Section> l = {
      {"imu",
       {{"accel_noise_density_mps2_per_rthz", {[](SensorDatasheet& s) -> double& { return s.imu.accel_noise_density_mps2_per_rthz; }, 1.0, 1e-6, 0.1}},
        {"gyro_noise_density_radps_per_rthz", {[](SensorDatasheet& s) -> double& { return s.imu.gyro_noise_density_radps_per_rthz; }, 1.0, 1e-7, 0.01}},
        {"accel_bias_random_walk_mps2_per_rts", {[](SensorDatasheet& s) -> double& { return s.imu.accel_bias_random_walk_mps2_per_rts; }, 1.0, 0.0, 0.1}},
        {"gyro_bias_random_walk_radps_per_rts", {[](SensorDatasheet& s) -> double& { return s.imu.gyro_bias_random_walk_radps_per_rts; }, 1.0, 0.0, 0.01}},
        {"accel_bias_initial_sigma_mps2", {[](SensorDatasheet& s) -> double& { return s.imu.accel_bias_initial_sigma_mps2; }, 1.0, 1e-4, 2.0}},
        {"gyro_bias_initial_sigma_radps", {[](SensorDatasheet& s) -> double& { return s.imu.gyro_bias_initial_sigma_radps; }, 1.0, 1e-6, 0.1}}}},
      {"ahrs",
       {{"roll_pitch_sigma_deg", {[](SensorDatasheet& s) -> double& { return s.roll_pitch_sigma_rad; }, kDeg, 0.01, 10.0}},
        {"heading_bias_initial_sigma_deg", {[](SensorDatasheet& s) -> double& { return s.heading_bias.initial_sigma_rad; }, kDeg, 0.01, 30.0}},
        {"heading_bias_random_walk_deg_per_rts", {[](SensorDatasheet& s) -> double& { return s.heading_bias.random_walk_rad_per_rts; }, kDeg, 0.0, 5.0}},
        {"slow_tilt_sigma_deg", {[](SensorDatasheet& s) -> double& { return s.ahrs_tilt.sigma_rad; }, kDeg, 0.0, 10.0}},
        {"slow_tilt_tau_s", {[](SensorDatasheet& s) -> double& { return s.ahrs_tilt.tau_s; }, 1.0, 1.0, 3600.0}}}},
      {"baro", {{"sigma_m", {[](SensorDatasheet& s) -> double& { return s.baro_sigma_m; }, 1.0, 0.01, 100.0}}}},
      {"camera",
       {{"scale_initial_sigma_percent", {[](SensorDatasheet& s) -> double& { return s.vo_scale.initial_sigma; }, 0.01, 0.05, 20.0}},
        {"scale_random_walk_percent_per_rts", {[](SensorDatasheet& s) -> double& { return s.vo_scale.random_walk_per_rts; }, 0.01, 0.0, 1.0}},
        {"tilt_initial_sigma_deg", {[](SensorDatasheet& s) -> double& { return s.camera_tilt.initial_sigma_rad; }, kDeg, 0.001, 10.0}},
        {"tilt_random_walk_deg_per_rts", {[](SensorDatasheet& s) -> double& { return s.camera_tilt.random_walk_rad_per_rts; }, kDeg, 0.0, 1.0}},
        {"time_offset_initial_sigma_ms", {[](SensorDatasheet& s) -> double& { return s.camera_time.initial_sigma_s; }, 1e-3, 0.0, 500.0}},
        {"time_offset_random_walk_ms_per_rts", {[](SensorDatasheet& s) -> double& { return s.camera_time.random_walk_s_per_rts; }, 1e-3, 0.0, 10.0}}}},
  };
  return l;
}

std::string keys_of(const Section& s) {
  std::string out;
  for (const auto& [k, _] : s) out += (out.empty() ? "" : ", ") + k;
  return out;
}

}  // namespace

SensorDatasheet load_sensor_datasheet(const std::string& path, const SensorDatasheet& defaults) {
  auto fail = [&](const YAML::Mark& m, const std::string& msg) { return detail::error_at(path, m, msg); };
  const YAML::Node root = detail::load_yaml(path, "sensor datasheet file");
  SensorDatasheet out = defaults;
  if (root.IsNull()) return out;
  if (!root.IsMap()) throw fail(root.Mark(), "expected the sections imu, ahrs, baro and camera");
  for (const auto& sec : root) {
    const std::string name = sec.first.IsScalar() ? sec.first.Scalar() : std::string();
    const auto it = layout().find(name);
    if (it == layout().end()) throw fail(sec.first.Mark(), "unknown section '" + name + "' (sections: imu, ahrs, baro, camera)");
    if (sec.second.IsNull()) continue;
    if (!sec.second.IsMap()) throw fail(sec.second.Mark(), "section '" + name + "' must map keys to numbers");
    for (const auto& kv : sec.second) {
      const std::string key = kv.first.IsScalar() ? kv.first.Scalar() : std::string();
      const auto k = it->second.find(key);
      if (k == it->second.end())
        throw fail(kv.first.Mark(), "unknown key '" + key + "' in " + name + " (keys: " + keys_of(it->second) + ")");
      double v = 0.0;
      try {
        if (!kv.second.IsScalar()) throw YAML::Exception(kv.second.Mark(), "not a scalar");
        v = kv.second.as<double>();
      } catch (const YAML::Exception&) {
        throw fail(kv.second.Mark(), name + "." + key + " must be a number");
      }
      if (!std::isfinite(v) || v < k->second.min || v > k->second.max)
        throw fail(kv.second.Mark(), name + "." + key + " = " + kv.second.Scalar() + " is outside " +
                                         std::to_string(k->second.min) + " .. " + std::to_string(k->second.max) +
                                         " (check the unit in the key's name)");
      k->second.field(out) = v * k->second.to_si;
    }
  }
  return out;
}

}  // namespace orthonav::config
