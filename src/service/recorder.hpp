// `orthonav run --record DIR`: writes the live run as a replay dataset (frames as JPEG, IMU, the
// autopilot's attitude and altitude per frame, the estimate as GPS_INPUT sent, and truth from the
// simulator's pose or the autopilot's own GPS fix when it has one), so a flight with GPS can be
// replayed and scored offline before orthonav is trusted without it.
#pragma once

#include <filesystem>
#include <mutex>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "dataset/dataset.hpp"
#include "estimation/eskf_output.hpp"

namespace orthonav::service {

class Recorder {
 public:
  // Creates DIR/frames; throws std::runtime_error when it cannot.
  Recorder(std::filesystem::path dir, geo::CameraModel camera, std::string map, std::string dem,
           double ground_elevation_m);
  void imu(const dataset::ImuSample& s);                     // nav thread
  void frame(const dataset::FrameRecord& r, const cv::Mat& image);  // nav thread
  void truth(const dataset::TruthRecord& t);                 // any thread
  void sent(const estimation::eskf::GpsOutputSnapshot& s);   // nav thread
  void started(const geo::LatLonAlt& fix, double sigma_m, const Eigen::Vector3d& v_ned_mps);
  // Writes the CSV files and flight.yaml (times relative to the first IMU sample or frame).
  void finish();
  long frames() const { return static_cast<long>(frames_.size()); }

 private:
  std::filesystem::path dir_;
  dataset::FlightInfo info_;
  bool started_ = false;
  std::vector<dataset::ImuSample> imu_;
  std::vector<dataset::FrameRecord> frames_;
  std::vector<estimation::eskf::GpsOutputSnapshot> sent_;
  std::mutex truth_mutex_;
  std::vector<dataset::TruthRecord> truth_;
  bool finished_ = false;
  long write_errors_ = 0;
};

}  // namespace orthonav::service
