// The camera model every module shares (vision, simulator, localization, the live camera, replay):
// a pinhole with OpenCV's distortion model and its mounting on the aircraft. Camera frame: x right,
// y down, z along the optical axis.
#pragma once

#include <array>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace orthonav::geo {

struct CameraModel {
  int width_px = 0;
  int height_px = 0;
  double fx_px = 0, fy_px = 0, cx_px = 0, cy_px = 0;
  std::array<double, 5> distortion{};  // k1, k2, p1, p2, k3
  Eigen::Quaterniond q_cam_to_body = Eigen::Quaterniond::Identity();

  // Nadir mounting: image up = aircraft nose, image right = right wing, optical axis = body down.
  static Eigen::Quaterniond nadir_mount();
};

}  // namespace orthonav::geo
