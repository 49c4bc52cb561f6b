// A camera measured as an integrator checks it before a flight: frames for a few seconds, their
// rate and spacing, size, channels and texture (corners per megapixel). Shared by `orthonav camera
// check` and `orthonav doctor`.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "camera/frame_source.hpp"

namespace orthonav::camera {

struct CameraCheck {
  std::string source;
  std::string error;      // open or read failure; "" when none
  std::size_t frames = 0;
  bool end_of_stream = false;
  std::optional<double> rate_hz;  // from the exposure spacing (2+ frames)
  double spacing_mean_ms = 0, spacing_std_ms = 0, spacing_min_ms = 0, spacing_max_ms = 0;
  bool time_ordered = true;
  cv::Size size;
  int channels = 0;
  double keypoints_per_megapixel = 0.0;
  std::vector<cv::Mat> kept;  // the first frames, as asked
};

// Opens `source`, reads for `seconds` on `clock`, closes it. Never throws for a camera fault: the
// result's error says what went wrong.
CameraCheck measure_camera(FrameSource& source, const std::function<double()>& clock, double seconds, int keep_frames = 0);

nlohmann::json to_json(const CameraCheck& c);

}  // namespace orthonav::camera
