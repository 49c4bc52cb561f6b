#include "camera/camera_check.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace orthonav::camera {

CameraCheck measure_camera(FrameSource& source, const std::function<double()>& clock, double seconds, int keep_frames) {
  CameraCheck c;
  c.source = source.describe();
  if (auto err = source.open(); !err.empty()) {
    c.error = err;
    return c;
  }
  std::vector<double> stamps, keypoints;
  const double t0 = clock();
  while (clock() - t0 < seconds) {
    CapturedFrame f;
    const auto r = source.read(f, 200);
    if (r.status == ReadStatus::kTimeout) continue;
    if (r.status != ReadStatus::kFrame) {
      c.end_of_stream = r.status == ReadStatus::kEnd;
      if (!c.end_of_stream) c.error = r.error;
      break;
    }
    stamps.push_back(f.t_s);
    c.size = f.image.size();
    c.channels = f.image.channels();
    cv::Mat grey;
    if (f.image.channels() == 3) cv::cvtColor(f.image, grey, cv::COLOR_BGR2GRAY);
    else grey = f.image;
    std::vector<cv::Point2f> corners;
    cv::goodFeaturesToTrack(grey, corners, 2000, 0.01, 10.0);
    keypoints.push_back(1e6 * static_cast<double>(corners.size()) / static_cast<double>(grey.total()));
    if (static_cast<int>(c.kept.size()) < keep_frames) c.kept.push_back(f.image.clone());
  }
  source.close();
  c.frames = stamps.size();
  if (stamps.size() >= 2) {
    std::vector<double> d;
    for (std::size_t i = 1; i < stamps.size(); ++i) d.push_back(stamps[i] - stamps[i - 1]);
    double mean = 0, var = 0;
    for (double x : d) mean += x / static_cast<double>(d.size());
    for (double x : d) var += (x - mean) * (x - mean) / static_cast<double>(d.size());
    if (mean > 0) c.rate_hz = 1.0 / mean;
    c.spacing_mean_ms = 1e3 * mean;
    c.spacing_std_ms = 1e3 * std::sqrt(var);
    c.spacing_min_ms = 1e3 * *std::min_element(d.begin(), d.end());
    c.spacing_max_ms = 1e3 * *std::max_element(d.begin(), d.end());
    c.time_ordered = std::all_of(d.begin(), d.end(), [](double x) { return x > 0; });
  }
  for (double k : keypoints) c.keypoints_per_megapixel += k / static_cast<double>(keypoints.size());
  return c;
}

nlohmann::json to_json(const CameraCheck& c) {
  nlohmann::json j;
  j["source"] = c.source;
  j["frames"] = c.frames;
  j["end_of_stream"] = c.end_of_stream;
  if (!c.error.empty()) j["error"] = c.error;
  if (c.rate_hz) {
    j["rate_hz"] = *c.rate_hz;
    j["exposure_spacing_ms"] = {{"mean", c.spacing_mean_ms}, {"std", c.spacing_std_ms}, {"min", c.spacing_min_ms},
                                {"max", c.spacing_max_ms}};
    j["time_ordered"] = c.time_ordered;
  }
  if (c.frames > 0) {
    j["frame_size"] = {c.size.width, c.size.height};
    j["channels"] = c.channels;
    j["keypoints_per_megapixel"] = c.keypoints_per_megapixel;
  }
  return j;
}

}  // namespace orthonav::camera
