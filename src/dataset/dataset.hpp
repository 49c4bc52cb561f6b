// The replay dataset: what a recorded (or simulated) flight gives the estimator — camera model,
// frames with autopilot telemetry, IMU — and, kept apart so the estimator never sees it, ground truth.
// Format documented in docs/replay_format.md. Parse errors name the file, line and column.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/geo.hpp"

namespace orthonav::dataset {

// A malformed dataset file. what() reads "<file>:<line>:<column>: <problem>" (line/column 0 when the
// problem is not tied to one place).
class DatasetError : public std::runtime_error {
 public:
  DatasetError(const std::string& file, int line, int column, const std::string& problem);
  const std::string& file() const { return file_; }
  int line() const { return line_; }
  int column() const { return column_; }

 private:
  std::string file_;
  int line_, column_;
};

// flight.yaml
struct FlightInfo {
  std::string name;
  geo::CameraModel camera;
  std::string map;                     // imagery to match against; relative paths are relative to the dataset
  std::string dem;                     // optional terrain heights (GeoTIFF/VRT), same reference as alt_m
  geo::LatLonAlt initial_fix;          // as the autopilot gives it at start (last GPS), alt above ellipsoid
  double initial_fix_sigma_m = 5.0;    // 1-sigma horizontal accuracy of that fix
  Eigen::Vector3d initial_v_ned_mps = Eigen::Vector3d::Zero();
  double ground_elevation_m = 0.0;     // flat-terrain height (same reference as alt_m) when no DEM is given
  double frame_rate_hz = 3.0;
  std::string notes;
};

// frames.csv: t_s,image[,alt_m,roll_deg,pitch_deg,yaw_deg] — telemetry as the autopilot reports it.
struct FrameRecord {
  double t_s = 0.0;
  std::string image;  // relative to the dataset folder
  std::optional<double> alt_m;
  std::optional<double> roll_deg, pitch_deg, yaw_deg;  // all three or none
};

// imu.csv: t_s,gx,gy,gz,ax,ay,az — body FRD, rad/s and m/s^2 (specific force).
struct ImuSample {
  double t_s = 0.0;
  Eigen::Vector3d gyro_radps = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_mps2 = Eigen::Vector3d::Zero();
};

// truth.csv: t_s,lat_deg,lon_deg,alt_m[,roll_deg,pitch_deg,yaw_deg]
struct TruthRecord {
  double t_s = 0.0;
  geo::LatLonAlt position;
  std::optional<double> roll_deg, pitch_deg, yaw_deg;
};

struct Dataset {
  std::filesystem::path dir;
  FlightInfo flight;
  std::vector<FrameRecord> frames;  // sorted by t_s
  std::vector<ImuSample> imu;       // sorted by t_s; may be empty

  // Decodes one frame; throws DatasetError naming the image when it is missing or corrupt.
  cv::Mat load_image(const FrameRecord& frame) const;
  std::filesystem::path map_path() const;  // flight.map resolved against dir
  std::filesystem::path dem_path() const;  // flight.dem resolved against dir (empty: none)
};

// Loads flight.yaml, frames.csv and imu.csv (if present). Never reads truth.csv.
// A folder without flight.yaml but with geotagged JPEGs is read as a survey flight (see below).
Dataset load_dataset(const std::filesystem::path& dir);
// Ground truth for scoring only; empty when the dataset has none.
std::vector<TruthRecord> load_truth(const std::filesystem::path& dir);
// The truth record stamped t_s (within tolerance_s) in a time-ordered list, or null.
const TruthRecord* truth_at(const std::vector<TruthRecord>& truth, double t_s, double tolerance_s = 1e-3);

// A folder of geotagged JPEGs (EXIF GPS + DateTimeOriginal): frames in time order; EXIF positions
// become truth (load_truth returns them for such a folder), the first one the initial fix.
bool is_geotagged_jpeg_folder(const std::filesystem::path& dir);

// Writers used by the simulator and tests (images are written by the caller).
void write_flight_yaml(const std::filesystem::path& file, const FlightInfo& flight);
void write_frames_csv(const std::filesystem::path& file, const std::vector<FrameRecord>& frames);
void write_imu_csv(const std::filesystem::path& file, const std::vector<ImuSample>& imu);
void write_truth_csv(const std::filesystem::path& file, const std::vector<TruthRecord>& truth);

}  // namespace orthonav::dataset
