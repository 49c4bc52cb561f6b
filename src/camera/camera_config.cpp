#include "camera/camera_config.hpp"

#include <cmath>
#include <filesystem>

#include <opencv2/core.hpp>

#include "sim/camera.hpp"

namespace orthonav::camera {

CameraConfig default_camera_config() {
  CameraConfig c;
  c.model = sim::make_nadir_camera(960, 720, 60.0);
  return c;
}

namespace {

std::vector<double> numbers(const cv::FileNode& n, const std::string& key, const std::string& file) {
  std::vector<double> v;
  if (n.empty()) return v;
  if (n.isMap()) {  // !!opencv-matrix
    cv::Mat m;
    n >> m;
    m.convertTo(m, CV_64F);
    v.assign(m.begin<double>(), m.end<double>());
  } else if (n.isSeq()) {
    for (const auto& e : n) {
      if (!e.isReal() && !e.isInt()) throw CameraConfigError(file + ": " + key + " must be a list of numbers");
      v.push_back(static_cast<double>(e));
    }
  } else {
    throw CameraConfigError(file + ": " + key + " must be a matrix or a list of numbers");
  }
  for (double x : v)
    if (!std::isfinite(x)) throw CameraConfigError(file + ": " + key + " has a value that is not a finite number");
  return v;
}

double number_or(const cv::FileNode& n, double fallback, const std::string& key, const std::string& file) {
  if (n.empty()) return fallback;
  if (!n.isReal() && !n.isInt()) throw CameraConfigError(file + ": " + key + " must be a number");
  const double v = static_cast<double>(n);
  if (!std::isfinite(v)) throw CameraConfigError(file + ": " + key + " must be finite");
  return v;
}

}  // namespace

CameraConfig load_camera_config(const std::string& path) {
  if (!std::filesystem::exists(path)) throw CameraConfigError("camera config '" + path + "' does not exist");
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ | cv::FileStorage::FORMAT_YAML))
      throw CameraConfigError("cannot read camera config '" + path + "'");
  } catch (const cv::Exception& e) {
    throw CameraConfigError("camera config '" + path + "' is not valid YAML: " + e.what());
  }
  CameraConfig c;
  const auto root = fs.root();
  const int w = static_cast<int>(number_or(root["image_width"], 0, "image_width", path));
  const int h = static_cast<int>(number_or(root["image_height"], 0, "image_height", path));
  if (w < 64 || h < 64 || w > 8192 || h > 8192)
    throw CameraConfigError(path + ": image_width and image_height must be given, 64..8192 pixels");
  const auto k = numbers(root["camera_matrix"], "camera_matrix", path);
  if (k.size() != 9) throw CameraConfigError(path + ": camera_matrix must be 3x3 (fx 0 cx; 0 fy cy; 0 0 1)");
  if (!(k[0] > 0 && k[4] > 0) || k[8] != 1.0)
    throw CameraConfigError(path + ": camera_matrix needs positive fx, fy and a last row 0 0 1");
  const auto d = numbers(root["distortion_coefficients"], "distortion_coefficients", path);
  if (!d.empty() && d.size() != 4 && d.size() != 5)
    throw CameraConfigError(path + ": distortion_coefficients must be k1 k2 p1 p2 [k3] (the rational model is not supported)");
  c.model.width_px = w;
  c.model.height_px = h;
  c.model.fx_px = k[0];
  c.model.fy_px = k[4];
  c.model.cx_px = k[2];
  c.model.cy_px = k[5];
  c.model.distortion = {};
  for (size_t i = 0; i < d.size(); ++i) c.model.distortion[i] = d[i];
  c.model.q_cam_to_body = geo::CameraModel::nadir_mount();
  const auto rpy = numbers(root["camera_to_body_rpy_deg"], "camera_to_body_rpy_deg", path);
  if (!rpy.empty()) {
    if (rpy.size() != 3) throw CameraConfigError(path + ": camera_to_body_rpy_deg must be [roll, pitch, yaw]");
    for (double a : rpy)
      if (std::fabs(a) > 30.0) throw CameraConfigError(path + ": camera_to_body_rpy_deg beyond 30 deg: this is a nadir camera");
    constexpr double kDeg = 3.141592653589793 / 180.0;
    const Eigen::Quaterniond mis = Eigen::AngleAxisd(rpy[2] * kDeg, Eigen::Vector3d::UnitZ()) *
                                   Eigen::AngleAxisd(rpy[1] * kDeg, Eigen::Vector3d::UnitY()) *
                                   Eigen::AngleAxisd(rpy[0] * kDeg, Eigen::Vector3d::UnitX());
    c.model.q_cam_to_body = (mis * c.model.q_cam_to_body).normalized();
  }
  c.latency_s = number_or(root["latency_s"], c.latency_s, "latency_s", path);
  c.time_offset_s = number_or(root["time_offset_s"], c.time_offset_s, "time_offset_s", path);
  c.rate_hz = number_or(root["rate_hz"], c.rate_hz, "rate_hz", path);
  if (c.latency_s < 0 || c.latency_s > 1.0) throw CameraConfigError(path + ": latency_s must be 0..1 s");
  if (std::fabs(c.time_offset_s) > 1.0) throw CameraConfigError(path + ": time_offset_s must be within +-1 s");
  if (!(c.rate_hz > 0.2 && c.rate_hz <= 30.0)) throw CameraConfigError(path + ": rate_hz must be in (0.2, 30]");
  return c;
}

}  // namespace orthonav::camera
