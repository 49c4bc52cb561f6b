#include "geo/camera_model.hpp"

namespace orthonav::geo {

Eigen::Quaterniond CameraModel::nadir_mount() {
  // Columns are the camera axes in body FRD: x -> right wing, y -> aft (image top = nose), z -> down.
  Eigen::Matrix3d r_cam_to_body;
  // clang-format off
  r_cam_to_body << 0, -1, 0,
                   1, 0, 0,
                   0, 0, 1;
  // clang-format on
  return Eigen::Quaterniond(r_cam_to_body);
}

}  // namespace orthonav::geo
