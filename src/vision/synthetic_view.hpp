// Synthetic camera frames rendered from a map (flat ground, or a given terrain): what the nadir
// camera would see at a pose. Used by tests, the benchmark and `orthonav match --render` to exercise matching without a
// flight; the simulator has its own, richer renderer.
#pragma once

#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/attitude.hpp"
#include "geo/geo.hpp"
#include "maps/map_source.hpp"
#include "vision/camera_geometry.hpp"

namespace orthonav::vision {

struct ViewPose {
  geo::LatLon position;   // aircraft
  geo::EulerRad attitude; // body-to-NED
  double height_agl_m = 500.0;
  HeightBelow height_below = {}; // terrain around the nadir; empty: flat at height_agl_m
};

// BGR frame of camera.width_px x camera.height_px; black where the map has no imagery. Empty when
// the pose or camera is unusable.
cv::Mat render_view(const maps::MapSource& map, const geo::CameraModel& camera, const ViewPose& pose);

}  // namespace orthonav::vision
