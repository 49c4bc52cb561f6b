#include "dataset/dataset.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>

#include "dataset/internal.hpp"

namespace orthonav::dataset {

namespace fs = std::filesystem;

namespace {

std::string located(const std::string& file, int line, int column, const std::string& problem) {
  std::string where = file;
  if (line > 0) where += ":" + std::to_string(line);
  if (line > 0 && column > 0) where += ":" + std::to_string(column);
  return where + ": " + problem;
}

void require_folder(const fs::path& dir) {
  std::error_code error;
  if (!fs::exists(dir, error))
    throw DatasetError(dir.string(), 0, 0,
                       "dataset folder not found; pass a folder with flight.yaml and frames.csv, "
                       "or a folder of geotagged JPEG photos");
  if (!fs::is_directory(dir, error))
    throw DatasetError(dir.string(), 0, 0, "not a folder; pass the dataset folder, not a file in it");
}

}  // namespace

DatasetError::DatasetError(const std::string& file, int line, int column, const std::string& problem)
    : std::runtime_error(located(file, line, column, problem)), file_(file), line_(line), column_(column) {}


cv::Mat Dataset::load_image(const FrameRecord& frame) const {
  const fs::path file = dir / frame.image;
  std::error_code error;
  if (!fs::is_regular_file(file, error))
    throw DatasetError(file.string(), 0, 0,
                       "image of the frame at t_s " + std::to_string(frame.t_s) +
                           " not found; frames.csv names images relative to the dataset folder");
  cv::Mat image;
  try {
    image = cv::imread(file.string(), cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    throw DatasetError(file.string(), 0, 0, std::string("cannot decode image: ") + e.what());
  }
  if (image.empty()) throw DatasetError(file.string(), 0, 0, "cannot decode image (corrupt or not an image file)");
  return image;
}

const TruthRecord* truth_at(const std::vector<TruthRecord>& truth, double t_s, double tolerance_s) {
  const auto it = std::lower_bound(truth.begin(), truth.end(), t_s - tolerance_s,
                                   [](const TruthRecord& r, double t) { return r.t_s < t; });
  return it != truth.end() && std::abs(it->t_s - t_s) <= tolerance_s ? &*it : nullptr;
}

fs::path Dataset::dem_path() const {
  if (flight.dem.empty()) return {};
  const fs::path dem(flight.dem);
  return dem.is_absolute() ? dem : dir / dem;
}

fs::path Dataset::map_path() const {
  if (flight.map.empty()) return {};
  const fs::path map(flight.map);
  return map.is_absolute() ? map : dir / map;
}

bool is_geotagged_jpeg_folder(const fs::path& dir) {
  std::error_code error;
  return fs::is_directory(dir, error) && !fs::exists(dir / "flight.yaml", error) && detail::has_geotagged_jpeg(dir);
}

Dataset load_dataset(const fs::path& dir) {
  require_folder(dir);
  if (is_geotagged_jpeg_folder(dir)) return detail::read_geotagged_folder(dir).dataset;

  std::error_code error;
  for (const char* name : {"flight.yaml", "frames.csv"})
    if (!fs::is_regular_file(dir / name, error))
      throw DatasetError((dir / name).string(), 0, 0,
                         std::string(name) +
                             " not found; a dataset folder needs flight.yaml and frames.csv "
                             "(or geotagged JPEG photos and no flight.yaml)");
  Dataset dataset;
  dataset.dir = dir;
  dataset.flight = detail::read_flight_yaml(dir / "flight.yaml");
  dataset.frames = detail::read_frames_csv(dir / "frames.csv");
  if (dataset.frames.empty())
    throw DatasetError((dir / "frames.csv").string(), 0, 0, "no frames; add at least one row after the header");
  if (fs::exists(dir / "imu.csv", error)) dataset.imu = detail::read_imu_csv(dir / "imu.csv");
  return dataset;
}

std::vector<TruthRecord> load_truth(const fs::path& dir) {
  require_folder(dir);
  std::error_code error;
  if (fs::exists(dir / "truth.csv", error)) return detail::read_truth_csv(dir / "truth.csv");
  if (is_geotagged_jpeg_folder(dir)) return detail::read_geotagged_folder(dir).truth;
  return {};
}

}  // namespace orthonav::dataset
