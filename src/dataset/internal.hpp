// Internal to the dataset library: the pieces dataset.cpp stitches together.
#pragma once

#include <filesystem>
#include <vector>

#include "dataset/dataset.hpp"

namespace orthonav::dataset::detail {

FlightInfo read_flight_yaml(const std::filesystem::path& file);

std::vector<FrameRecord> read_frames_csv(const std::filesystem::path& file);
std::vector<ImuSample> read_imu_csv(const std::filesystem::path& file);
std::vector<TruthRecord> read_truth_csv(const std::filesystem::path& file);

// A folder of geotagged photos read as a flight: EXIF positions become both the initial fix and truth.
struct GeotaggedFlight {
  Dataset dataset;
  std::vector<TruthRecord> truth;  // one per frame, same t_s
};
GeotaggedFlight read_geotagged_folder(const std::filesystem::path& dir);
bool has_geotagged_jpeg(const std::filesystem::path& dir);

}  // namespace orthonav::dataset::detail
