// Object localization (S6): a pixel of the nav camera or of the gimballed AI camera, the aircraft's
// estimated position, attitude and their uncertainty in; the ground point the pixel sees (the ray
// through the camera model, mounting/gimbal and attitude, intersected with the terrain) and its
// horizontal covariance (first order) out. Pure geometry: no files, threads or clocks.
#pragma once

#include <functional>
#include <optional>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/attitude.hpp"
#include "geo/geo.hpp"

namespace orthonav::localize {

// A camera on a two-axis gimbal: pan clockwise from the nose about body down, tilt below the
// body's horizontal plane (90 = straight down), zoom as a focal-length multiplier.
struct Gimbal {
  double pan_deg = 0.0;
  double tilt_deg = 90.0;
  double zoom = 1.0;
};
// The camera model with the gimbal's mounting and zoom applied (intrinsics at zoom 1 in).
geo::CameraModel gimballed_camera(const geo::CameraModel& intrinsics, const Gimbal& g);

struct AircraftState {
  geo::LatLonAlt position;                                    // alt: same reference as the terrain
  Eigen::Matrix3d cov_ned_m2 = Eigen::Matrix3d::Identity();  // position (north, east, down)
  geo::EulerRad attitude;                                     // body-to-NED, heading corrected
  // Attitude error as a small rotation in NED (roll/pitch/yaw sigmas near level flight), rad^2.
  Eigen::Matrix3d cov_attitude_rad2 = Eigen::Matrix3d::Identity() * 1e-6;
};

struct LocalizeOptions {
  double pixel_sigma_px = 2.0;     // where the detector puts the object
  double ground_sigma_m = 5.0;     // terrain height error (DEM or flat assumption)
  double max_slant_range_m = 5000.0;
  double min_depression_deg = 3.0;  // flatter rays are refused: the error grows without bound
};

// Terrain height at a point (same reference as AircraftState::position.alt_m); nullopt = unknown.
using TerrainFn = std::function<std::optional<double>(const geo::LatLon&)>;

struct GroundPoint {
  bool ok = false;
  std::string why;  // when not ok
  geo::LatLonAlt position;
  Eigen::Matrix2d cov_ne_m2 = Eigen::Matrix2d::Zero();
  double sigma_h_m = 0.0;  // sqrt(trace): DRMS, as horiz_accuracy
  double slant_range_m = 0.0;
  bool terrain_from_dem = false;
};

// `terrain` may be empty: flat ground at flat_ground_alt_m. Never throws.
GroundPoint localize_pixel(const geo::CameraModel& camera, const cv::Point2d& pixel, const AircraftState& aircraft,
                           const TerrainFn& terrain, double flat_ground_alt_m, const LocalizeOptions& options = {});

// How long before now a request's pixel was seen, from the stamp it gives (its frame's exposure,
// Unix s; none: now): age_s >= 0, or `error` when older than max_age_s (no pose kept that far back)
// or more than max_future_s ahead (the two computers' clocks disagree).
struct RequestAge {
  double age_s = 0.0;
  std::string error;
};
RequestAge request_age(const std::optional<double>& t_unix_s, double unix_now_s, double max_age_s,
                       double max_future_s = 0.2);

// The ray's direction in NED for a (distorted) pixel: exposed for the Jacobian tests.
Eigen::Vector3d pixel_ray_ned(const geo::CameraModel& camera, const cv::Point2d& pixel, const Eigen::Matrix3d& r_body_to_ned);

}  // namespace orthonav::localize
