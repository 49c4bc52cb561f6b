#include "vision/synthetic_view.hpp"

#include <algorithm>
#include <cmath>

#include "vision/camera_geometry.hpp"

namespace orthonav::vision {

cv::Mat render_view(const maps::MapSource& map, const geo::CameraModel& camera, const ViewPose& pose) {
  const GroundProjector proj(camera, pose.attitude, pose.height_agl_m, pose.height_below);
  if (!proj.valid() || !geo::is_valid(pose.position)) return {};
  double extent = 0;
  for (const auto& p : proj.footprint_en_m(8)) extent = std::max(extent, p.norm());
  if (!(extent > 0)) return {};
  // Ground sampled at the camera's own resolution (capped so huge footprints stay bounded).
  const double gsd = std::max({proj.nadir_gsd_m(), map.native_gsd_m() / 4.0, 2.0 * extent / 4000.0});
  const int side = int(std::ceil(2.0 * extent / gsd)) + 4;
  const maps::MapWindow w = map.window({pose.position, gsd, 0.0, side, side});
  const double c = (side - 1) / 2.0;
  return render_camera_view(w.image, gsd, cv::Point2d(c, c), proj);
}

}  // namespace orthonav::vision
