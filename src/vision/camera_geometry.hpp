// Ground geometry of a calibrated camera on an aircraft: image pixel <-> ground point, both as
// east/north metres from the aircraft's nadir point, from the camera model, the autopilot attitude
// and the height above ground (flat, or terrain given as heights around the nadir). VO de-rotates
// with it; the satellite matcher orthorectifies with it.
#pragma once

#include <functional>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/attitude.hpp"

namespace orthonav::vision {

// The camera's height above the ground at a horizontal offset (east, north metres) from its nadir
// point: terrain around the aircraft, e.g. from a DEM. NaN where unknown (the nadir height is used
// there). An empty function is flat ground at the nadir height.
using HeightBelow = std::function<double(const Eigen::Vector2d& offset_en_m)>;

class GroundProjector {
 public:
  // attitude: body-to-NED (3-2-1 Euler, as the autopilot reports it). height_agl_m > 0: straight
  // below the camera. With height_below, each ray is intersected with that terrain instead of the
  // plane at height_agl_m, so points on a slope or a ridge land where they are.
  GroundProjector(const geo::CameraModel& camera, const geo::EulerRad& attitude, double height_agl_m,
                  HeightBelow height_below = {});

  // False for an unusable camera model, attitude or height; every query then fails.
  bool valid() const { return valid_; }
  double height_agl_m() const { return height_m_; }
  bool has_terrain() const { return bool(height_below_); }
  // Ground metres per pixel straight below the camera's optical centre (h / f).
  double nadir_gsd_m() const;
  const geo::CameraModel& camera() const { return camera_; }

  // Rays flatter than this (angle below the horizon) are treated as not hitting the ground, so
  // a strongly tilted frame never produces points kilometres away.
  static constexpr double kMinDepressionRad = 0.25;
  // Terrain intersection: fixed-point steps (ground point -> terrain height under it -> ground
  // point) until it moves less than the tolerance. Each step shrinks the error by slope x
  // tan(off-nadir angle); a ray that grazes steeper terrain does not converge and counts as a miss.
  static constexpr int kTerrainIterations = 12;
  static constexpr double kTerrainToleranceM = 0.05;

  // Distorted pixel -> ground east/north metres from the nadir point; nullopt above the horizon.
  std::optional<Eigen::Vector2d> pixel_to_ground_en_m(const cv::Point2d& px) const;
  // Ground east/north metres from the nadir point -> distorted pixel; nullopt behind the camera.
  std::optional<cv::Point2d> ground_en_to_pixel(const Eigen::Vector2d& en_m) const;
  // Batch form (one undistortPoints call); ok[i] = 0 where the ray misses the ground.
  void pixels_to_ground_en_m(const std::vector<cv::Point2f>& px, std::vector<Eigen::Vector2d>& en_m,
                             std::vector<unsigned char>& ok) const;
  // Ground outline of the image border (east/north metres), clipped to rays that hit the ground.
  std::vector<Eigen::Vector2d> footprint_en_m(int samples_per_edge = 8) const;

 private:
  bool valid_ = false;
  geo::CameraModel camera_;
  double height_m_ = 0.0;
  HeightBelow height_below_;
  Eigen::Matrix3d r_cam_to_ned_ = Eigen::Matrix3d::Identity();
  cv::Mat k_, dist_;
  std::optional<Eigen::Vector2d> ray_to_ground(const Eigen::Vector3d& ray_cam) const;
  double height_below_at(const Eigen::Vector2d& en_m) const;
};

// A frame resampled onto the ground: north-up, square pixels of gsd_m, pixel (u, v) at
// east/north metres origin_en_m + (u * gsd, -v * gsd) from the aircraft's nadir point.
struct OrthoImage {
  cv::Mat image;  // CV_8UC1 grey
  cv::Mat valid;  // CV_8UC1, 255 where a frame pixel landed
  double gsd_m = 0.0;
  Eigen::Vector2d origin_en_m = Eigen::Vector2d::Zero();
  Eigen::Vector2d pixel_to_en_m(double u, double v) const { return origin_en_m + Eigen::Vector2d(u * gsd_m, -v * gsd_m); }
  Eigen::Vector2d en_m_to_pixel(const Eigen::Vector2d& en) const {
    return {(en.x() - origin_en_m.x()) / gsd_m, (origin_en_m.y() - en.y()) / gsd_m};
  }
  bool empty() const { return image.empty(); }
};

// Orthorectifies `frame` (grey or BGR, as captured) at gsd_m; the output is at most max_side_px on
// its longer side (the footprint is cropped around the nadir point beyond that). Empty on bad input.
OrthoImage orthorectify(const cv::Mat& frame, const GroundProjector& projector, double gsd_m, int max_side_px = 2048);

// Renders what the camera would see of a north-up ground image (for tests, benches and the CLI's
// self-check): `ground_bgr` has square pixels of ground_gsd_m and the aircraft's nadir point at
// ground pixel nadir_px. Pixels that fall outside the ground image are black.
cv::Mat render_camera_view(const cv::Mat& ground_bgr, double ground_gsd_m, const cv::Point2d& nadir_px,
                           const GroundProjector& projector);

// Grey 8-bit view of any frame (BGR, BGRA, grey, 16-bit); empty when the input is unusable.
cv::Mat to_grey8(const cv::Mat& frame);

}  // namespace orthonav::vision
