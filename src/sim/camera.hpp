// The simulated nadir camera: pinhole + OpenCV distortion from image size and field of view, its
// pose from the aircraft truth, projection of ground points to pixels (cv::projectPoints-consistent)
// and the inverse, pixel ray to the flat ground, used by the renderer and the route planner.
#pragma once

#include <array>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "geo/camera_model.hpp"

namespace orthonav::sim {

// Mild barrel distortion of a small fixed-focus lens (k1, k2, p1, p2, k3).
inline constexpr std::array<double, 5> kDefaultDistortion{-0.05, 0.01, 0.0004, -0.0003, 0.0};

// fx = fy from the horizontal field of view; principal point at the image centre ((w-1)/2, (h-1)/2)
// in OpenCV's pixel-centre convention; mounted with geo::CameraModel::nadir_mount().
geo::CameraModel make_nadir_camera(int width_px, int height_px, double hfov_deg,
                                       const std::array<double, 5>& distortion = kDefaultDistortion);

// Camera pose in the local NED frame.
struct CameraPose {
  Eigen::Vector3d p_ned_m = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q_cam_to_ned = Eigen::Quaterniond::Identity();
};

// The camera sits at the aircraft reference point (no lever arm).
CameraPose camera_pose(const geo::CameraModel& camera, const Eigen::Vector3d& p_ned_m,
                       const Eigen::Quaterniond& q_body_to_ned);

// OpenCV's distortion of normalised image coordinates (x/z, y/z).
Eigen::Vector2d distort_normalized(const geo::CameraModel& camera, const Eigen::Vector2d& xy);
// Inverse of distort_normalized (iterative, converged to ~1e-12).
Eigen::Vector2d undistort_normalized(const geo::CameraModel& camera, const Eigen::Vector2d& xy_distorted);

// Pixel of a point in NED; nullopt when it is behind the camera.
std::optional<Eigen::Vector2d> project(const geo::CameraModel& camera, const CameraPose& pose,
                                       const Eigen::Vector3d& p_ned_m);

// Where the ray through pixel (u, v) meets the horizontal plane down = ground_down_m; nullopt when
// the ray does not go down to it.
std::optional<Eigen::Vector3d> ground_point(const geo::CameraModel& camera, const CameraPose& pose,
                                            const Eigen::Vector2d& pixel, double ground_down_m);

// Pixels on the image border (n per side, corners included) and an interior grid: the points the
// coverage checks project onto the ground.
std::vector<Eigen::Vector2d> footprint_probe_pixels(const geo::CameraModel& camera, int per_side = 6);

}  // namespace orthonav::sim
