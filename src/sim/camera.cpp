#include "sim/camera.hpp"

#include <cmath>

#include "sim/sim_error.hpp"
#include "sim/trajectory.hpp"

namespace orthonav::sim {

geo::CameraModel make_nadir_camera(int width_px, int height_px, double hfov_deg,
                                       const std::array<double, 5>& distortion) {
  if (width_px < 16 || height_px < 16) throw SimError("camera image must be at least 16x16 pixels");
  if (!(hfov_deg > 5.0 && hfov_deg < 150.0)) throw SimError("camera horizontal field of view must be in (5, 150) degrees");
  geo::CameraModel c;
  c.width_px = width_px;
  c.height_px = height_px;
  c.fx_px = 0.5 * width_px / std::tan(0.5 * hfov_deg * kDegToRad);
  c.fy_px = c.fx_px;
  c.cx_px = 0.5 * (width_px - 1);
  c.cy_px = 0.5 * (height_px - 1);
  c.distortion = distortion;
  c.q_cam_to_body = geo::CameraModel::nadir_mount();
  return c;
}

CameraPose camera_pose(const geo::CameraModel& camera, const Eigen::Vector3d& p_ned_m,
                       const Eigen::Quaterniond& q_body_to_ned) {
  return {p_ned_m, (q_body_to_ned * camera.q_cam_to_body).normalized()};
}

Eigen::Vector2d distort_normalized(const geo::CameraModel& camera, const Eigen::Vector2d& xy) {
  const auto& d = camera.distortion;
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
  return {x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
          y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y};
}

Eigen::Vector2d undistort_normalized(const geo::CameraModel& camera, const Eigen::Vector2d& xy_distorted) {
  // Newton iterations with a numeric Jacobian; the distortion is mild so this converges in a few.
  Eigen::Vector2d xy = xy_distorted;
  for (int it = 0; it < 20; ++it) {
    const Eigen::Vector2d r = distort_normalized(camera, xy) - xy_distorted;
    if (r.norm() < 1e-14) break;
    constexpr double h = 1e-7;
    Eigen::Matrix2d j;
    j.col(0) = (distort_normalized(camera, xy + Eigen::Vector2d(h, 0)) - distort_normalized(camera, xy - Eigen::Vector2d(h, 0))) / (2 * h);
    j.col(1) = (distort_normalized(camera, xy + Eigen::Vector2d(0, h)) - distort_normalized(camera, xy - Eigen::Vector2d(0, h))) / (2 * h);
    xy -= j.inverse() * r;
  }
  return xy;
}

std::optional<Eigen::Vector2d> project(const geo::CameraModel& camera, const CameraPose& pose,
                                       const Eigen::Vector3d& p_ned_m) {
  const Eigen::Vector3d x_cam = pose.q_cam_to_ned.conjugate() * (p_ned_m - pose.p_ned_m);
  if (x_cam.z() <= 1e-9) return std::nullopt;
  const Eigen::Vector2d d = distort_normalized(camera, Eigen::Vector2d(x_cam.x() / x_cam.z(), x_cam.y() / x_cam.z()));
  return Eigen::Vector2d(camera.fx_px * d.x() + camera.cx_px, camera.fy_px * d.y() + camera.cy_px);
}

std::optional<Eigen::Vector3d> ground_point(const geo::CameraModel& camera, const CameraPose& pose,
                                            const Eigen::Vector2d& pixel, double ground_down_m) {
  const Eigen::Vector2d xy_d((pixel.x() - camera.cx_px) / camera.fx_px, (pixel.y() - camera.cy_px) / camera.fy_px);
  const Eigen::Vector2d xy = undistort_normalized(camera, xy_d);
  const Eigen::Vector3d ray_ned = pose.q_cam_to_ned * Eigen::Vector3d(xy.x(), xy.y(), 1.0);
  const double height = ground_down_m - pose.p_ned_m.z();
  if (ray_ned.z() <= 1e-6 || height <= 0.0) return std::nullopt;
  return pose.p_ned_m + ray_ned * (height / ray_ned.z());
}

std::vector<Eigen::Vector2d> footprint_probe_pixels(const geo::CameraModel& camera, int per_side) {
  std::vector<Eigen::Vector2d> px;
  const double w = camera.width_px - 1, h = camera.height_px - 1;
  for (int i = 0; i <= per_side; ++i) {
    for (int j = 0; j <= per_side; ++j) {
      px.emplace_back(w * i / per_side, h * j / per_side);
    }
  }
  return px;
}

}  // namespace orthonav::sim
