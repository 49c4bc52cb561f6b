#include "service/state_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace orthonav::service {

namespace {

constexpr int kVersion = 1;

uint64_t fnv1a64(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

nlohmann::json to_json(const SavedState& s) {
  auto v3 = [](const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); };
  return {{"version", kVersion},
          {"wall_time_unix_s", s.wall_time_unix_s},
          {"lat_deg", s.position.lat_deg},
          {"lon_deg", s.position.lon_deg},
          {"alt_msl_m", s.position.alt_m},
          {"v_ned_mps", v3(s.v_ned_mps)},
          {"sigma_h_m", s.sigma_h_m},
          {"rpy_rad", {s.roll_rad, s.pitch_rad, s.yaw_rad}},
          {"accel_bias_mps2", v3(s.accel_bias_mps2)},
          {"gyro_bias_radps", v3(s.gyro_bias_radps)},
          {"heading_offset_rad", s.heading_offset_rad},
          {"heading_offset_sigma_rad", s.heading_offset_sigma_rad},
          {"vo_scale", s.vo_scale},
          {"vo_scale_sigma", s.vo_scale_sigma},
          {"camera_tilt_rad", {s.camera_tilt_rad.x(), s.camera_tilt_rad.y()}},
          {"camera_tilt_sigma_rad", s.camera_tilt_sigma_rad},
          {"camera_time_offset_s", s.camera_time_offset_s},
          {"camera_time_offset_sigma_s", s.camera_time_offset_sigma_s},
          {"since_last_fix_s", s.since_last_fix_s},
          {"source", s.source}};
}

void fsync_path(const std::string& path, int flags) {
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

}  // namespace

double unix_now_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void save_state(const std::string& path, const SavedState& s) {
  nlohmann::json body = to_json(s);
  const std::string text = body.dump();
  nlohmann::json file = {{"state", body}, {"fnv1a64", fnv1a64(text)}};
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << file.dump() << "\n";
    out.flush();
    if (!out) throw std::runtime_error("state file '" + tmp + "': cannot write (is the folder writable, the disk full?)");
  }
  // Data on disk before the name points at it; the rename itself made durable by the folder's fsync.
  fsync_path(tmp, O_WRONLY);
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error("state file '" + path + "': cannot rename the new state into place");
  const std::string dir = std::filesystem::path(path).parent_path().string();
  fsync_path(dir.empty() ? "." : dir, O_RDONLY | O_DIRECTORY);
}

std::variant<SavedState, StateRefused> load_state(const std::string& path, double now_unix_s, double max_age_s) {
  std::ifstream in(path);
  if (!in) return StateRefused{"no state file '" + path + "'"};
  std::stringstream buf;
  buf << in.rdbuf();
  SavedState s;
  try {
    const auto file = nlohmann::json::parse(buf.str());
    const auto& body = file.at("state");
    if (file.at("fnv1a64").get<uint64_t>() != fnv1a64(body.dump())) return StateRefused{"checksum mismatch (corrupt or edited)"};
    if (body.at("version").get<int>() != kVersion)
      return StateRefused{"written by another version (" + std::to_string(body.at("version").get<int>()) + ")"};
    auto v3 = [](const nlohmann::json& j) { return Eigen::Vector3d(j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()); };
    s.wall_time_unix_s = body.at("wall_time_unix_s").get<double>();
    s.position = {body.at("lat_deg").get<double>(), body.at("lon_deg").get<double>(), body.at("alt_msl_m").get<double>()};
    s.v_ned_mps = v3(body.at("v_ned_mps"));
    s.sigma_h_m = body.at("sigma_h_m").get<double>();
    const auto& rpy = body.at("rpy_rad");
    s.roll_rad = rpy.at(0).get<double>(), s.pitch_rad = rpy.at(1).get<double>(), s.yaw_rad = rpy.at(2).get<double>();
    s.accel_bias_mps2 = v3(body.at("accel_bias_mps2"));
    s.gyro_bias_radps = v3(body.at("gyro_bias_radps"));
    s.heading_offset_rad = body.at("heading_offset_rad").get<double>();
    s.heading_offset_sigma_rad = body.at("heading_offset_sigma_rad").get<double>();
    s.vo_scale = body.value("vo_scale", 1.0);  // written since the scale became a filter state
    s.vo_scale_sigma = body.value("vo_scale_sigma", 0.0);
    if (body.contains("camera_tilt_rad")) {  // written since the camera tilt became a filter state
      const auto& ct = body.at("camera_tilt_rad");
      s.camera_tilt_rad = {ct.at(0).get<double>(), ct.at(1).get<double>()};
      s.camera_tilt_sigma_rad = body.value("camera_tilt_sigma_rad", 0.0);
    }
    s.camera_time_offset_s = body.value("camera_time_offset_s", 0.0);  // written since session 18
    s.camera_time_offset_sigma_s = body.value("camera_time_offset_sigma_s", 0.0);
    s.since_last_fix_s = body.at("since_last_fix_s").get<double>();
    s.source = body.at("source").get<std::string>();
  } catch (const nlohmann::json::exception& e) {
    return StateRefused{std::string("unreadable (") + e.what() + ")"};
  }
  const bool finite = geo::is_valid(s.position) && std::isfinite(s.position.alt_m) && s.v_ned_mps.allFinite() &&
                      std::isfinite(s.sigma_h_m) && s.sigma_h_m > 0 && s.accel_bias_mps2.allFinite() &&
                      s.gyro_bias_radps.allFinite() && std::isfinite(s.heading_offset_rad) &&
                      std::isfinite(s.vo_scale) && std::isfinite(s.vo_scale_sigma) && s.camera_tilt_rad.allFinite() &&
                      std::isfinite(s.camera_tilt_sigma_rad) && std::isfinite(s.camera_time_offset_s) &&
                      std::isfinite(s.camera_time_offset_sigma_s);
  if (!finite) return StateRefused{"impossible values (non-finite or out of range)"};
  if (s.v_ned_mps.norm() > 150.0 || s.accel_bias_mps2.norm() > 5.0 || s.gyro_bias_radps.norm() > 0.5)
    return StateRefused{"implausible velocity or biases"};
  const double age = now_unix_s - s.wall_time_unix_s;
  if (!(age >= -5.0)) return StateRefused{"written in the future (clock changed?)"};
  if (age > max_age_s) {
    char b[96];
    std::snprintf(b, sizeof b, "stale: written %.0f s ago (limit %.0f s)", age, max_age_s);
    return StateRefused{b};
  }
  return s;
}

}  // namespace orthonav::service
