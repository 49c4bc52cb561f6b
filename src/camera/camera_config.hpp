// The nav camera as the service needs to know it: intrinsics and distortion in the layout OpenCV's
// calibration tools write (camera_matrix, distortion_coefficients, image_width, image_height), the
// camera-to-body rotation, the capture latency / time offset and the frame rate.
#pragma once

#include <stdexcept>
#include <string>

#include "geo/camera_model.hpp"

namespace orthonav::camera {

class CameraConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CameraConfig {
  geo::CameraModel model;
  // exposure = driver time stamp + time_offset_s, or (no usable stamp) arrival - latency_s.
  double latency_s = 0.03;
  double time_offset_s = 0.0;
  double rate_hz = 3.0;  // frames the pipeline takes (faster sources are decimated)
};

// The simulator's camera (960 x 720, 60 deg, mild barrel distortion, nadir mount).
CameraConfig default_camera_config();

// Reads a YAML file (OpenCV FileStorage, `%YAML:1.0` or plain YAML):
//   image_width, image_height            pixels
//   camera_matrix                         3x3 (opencv-matrix or a list of 9)
//   distortion_coefficients              k1 k2 p1 p2 [k3] (opencv-matrix or list)
//   camera_to_body_rpy_deg               optional [roll, pitch, yaw] of the camera in the body frame
//                                         applied after the nadir mount (default 0 0 0 = looking down,
//                                         image up = nose)
//   latency_s, time_offset_s, rate_hz    optional
// Throws CameraConfigError naming the key that is missing or wrong.
CameraConfig load_camera_config(const std::string& path);

}  // namespace orthonav::camera
