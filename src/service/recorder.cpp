#include "service/recorder.hpp"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <spdlog/spdlog.h>

namespace orthonav::service {

Recorder::Recorder(std::filesystem::path dir, geo::CameraModel camera, std::string map, std::string dem,
                   double ground_elevation_m)
    : dir_(std::move(dir)) {
  std::error_code ec;
  std::filesystem::create_directories(dir_ / "frames", ec);
  if (ec) throw std::runtime_error("--record: cannot create " + (dir_ / "frames").string() + ": " + ec.message());
  info_.name = "orthonav run recording";
  info_.camera = camera;
  if (!map.empty()) info_.map = std::filesystem::absolute(map).string();
  if (!dem.empty()) info_.dem = std::filesystem::absolute(dem).string();
  info_.ground_elevation_m = ground_elevation_m;
  info_.notes = "recorded live by orthonav run; truth = the simulator's pose or the autopilot's GPS fix";
}

void Recorder::started(const geo::LatLonAlt& fix, double sigma_m, const Eigen::Vector3d& v_ned_mps) {
  if (started_) return;  // the first start is the flight's
  started_ = true;
  info_.initial_fix = fix;
  info_.initial_fix_sigma_m = sigma_m;
  info_.initial_v_ned_mps = v_ned_mps;
}

void Recorder::imu(const dataset::ImuSample& s) {
  if (started_) imu_.push_back(s);
}

void Recorder::frame(const dataset::FrameRecord& r, const cv::Mat& image) {
  if (!started_) return;
  char name[32];
  std::snprintf(name, sizeof name, "frames/%06zu.jpg", frames_.size());
  if (!cv::imwrite((dir_ / name).string(), image, {cv::IMWRITE_JPEG_QUALITY, 92})) {
    if (write_errors_++ == 0) spdlog::warn("record: cannot write {} (disk full?)", (dir_ / name).string());
    return;
  }
  dataset::FrameRecord rec = r;
  rec.image = name;
  frames_.push_back(rec);
}

void Recorder::truth(const dataset::TruthRecord& t) {
  std::lock_guard lock(truth_mutex_);
  if (truth_.empty() || t.t_s > truth_.back().t_s) truth_.push_back(t);
}

void Recorder::sent(const estimation::eskf::GpsOutputSnapshot& s) {
  if (s.valid) sent_.push_back(s);
}

void Recorder::finish() {
  if (finished_) return;
  finished_ = true;
  if (frames_.empty() && imu_.empty()) {
    spdlog::warn("record: nothing recorded (the estimator never started)");
    return;
  }
  try {
    dataset::write_imu_csv(dir_ / "imu.csv", imu_);
    dataset::write_frames_csv(dir_ / "frames.csv", frames_);
    {
      // Truth at the frame times (as a simulated dataset has it), interpolated from the stream.
      std::lock_guard lock(truth_mutex_);
      std::vector<dataset::TruthRecord> at_frames;
      for (const auto& f : frames_) {
        const auto it = std::lower_bound(truth_.begin(), truth_.end(), f.t_s,
                                         [](const dataset::TruthRecord& t, double v) { return t.t_s < v; });
        if (it == truth_.begin() || it == truth_.end()) continue;
        const auto& a = *(it - 1);
        const auto& b = *it;
        if (b.t_s - a.t_s > 1.0) continue;  // no truth across a gap
        const double u = (f.t_s - a.t_s) / (b.t_s - a.t_s);
        dataset::TruthRecord t = u < 0.5 ? a : b;
        t.t_s = f.t_s;
        t.position.lat_deg = a.position.lat_deg + u * (b.position.lat_deg - a.position.lat_deg);
        t.position.lon_deg = a.position.lon_deg + u * (b.position.lon_deg - a.position.lon_deg);
        t.position.alt_m = a.position.alt_m + u * (b.position.alt_m - a.position.alt_m);
        at_frames.push_back(t);
      }
      if (!at_frames.empty()) dataset::write_truth_csv(dir_ / "truth.csv", at_frames);
    }
    std::ofstream g(dir_ / "gps_input.csv");
    g << "t_s,lat_deg,lon_deg,alt_m,horiz_accuracy_m,fix_type,satellites,confidence,source\n";
    for (const auto& s : sent_) {
      char line[200];
      std::snprintf(line, sizeof line, "%.6f,%.9f,%.9f,%.2f,%.2f,%d,%d,%s,%s\n", s.t_s, s.position.lat_deg,
                    s.position.lon_deg, s.position.alt_m, s.horiz_accuracy_m, s.fix_type, s.satellites_visible,
                    estimation::eskf::to_string(s.confidence), s.source);
      g << line;
    }
    info_.frame_rate_hz = frames_.size() > 1 ? static_cast<double>(frames_.size() - 1) / (frames_.back().t_s - frames_.front().t_s) : 3.0;
    dataset::write_flight_yaml(dir_ / "flight.yaml", info_);
    spdlog::info("record: {} frames, {} IMU samples written to {}", frames_.size(), imu_.size(), dir_.string());
  } catch (const std::exception& e) {
    spdlog::error("record: writing {} failed: {}", dir_.string(), e.what());
  }
}

}  // namespace orthonav::service
