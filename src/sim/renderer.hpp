// Renders what the nadir camera sees of a georeferenced raster draped on the world's terrain: exact
// rays on a coarse pixel grid (pixel -> NED ray -> first hit on the terrain -> misregistered map
// position -> lat/lon -> raster pixel), bilinear in between, sampled from a mip pyramid blended per
// pixel by footprint size, so coarse camera pixels do not alias.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/geo.hpp"
#include "maps/geo_raster.hpp"
#include "sim/camera.hpp"
#include "sim/terrain.hpp"

namespace orthonav::sim {

struct RenderedView {
  cv::Mat radiance_bgr;     // CV_32FC3, 0..255 scale, before any sensor effect
  cv::Mat valid;            // CV_8UC1, 255 where the raster has imagery
  double missing_fraction = 0.0;  // share of pixels without imagery (rendered black)
};

class Renderer {
 public:
  // `frame`: the local NED frame of the camera poses; the ground is the plane down = ground_down_m.
  // `grid_step_px` (<= 16) is the spacing of the exactly cast rays.
  Renderer(const maps::GeoRaster& source, const geo::LocalFrame& frame, const geo::CameraModel& camera,
           double ground_down_m = 0.0, int grid_step_px = 16);
  // The world's terrain (rays meet its first surface) and where it shows the raster's content.
  Renderer(const maps::GeoRaster& source, const geo::LocalFrame& frame, const geo::CameraModel& camera,
           Terrain terrain, Misregistration misregistration, int grid_step_px = 16);

  RenderedView render(const CameraPose& pose) const;

  const geo::CameraModel& camera() const { return camera_; }
  int pyramid_levels() const { return static_cast<int>(pyramid_.size()); }

 private:
  maps::GeoRaster source_;
  geo::LocalFrame frame_;
  geo::CameraModel camera_;
  Terrain terrain_;
  Misregistration misregistration_;
  int step_;
  int grid_w_, grid_h_;
  std::vector<Eigen::Vector3d> grid_rays_cam_;  // undistorted camera rays (x, y, 1) at grid nodes
  std::vector<cv::Mat> pyramid_;                // level l: pyrDown^l of the raster image
};

}  // namespace orthonav::sim
