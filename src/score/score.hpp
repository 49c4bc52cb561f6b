// Honest scoring of an estimator run against ground truth it never saw: per-frame horizontal
// error, accuracy percentiles, coverage, dead-reckoning drift per km, calibration of the reported
// accuracy, timings; written as score.json, a per-frame CSV and PNG plots.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "dataset/dataset.hpp"
#include "geo/geo.hpp"

namespace orthonav::maps { class GeoRaster; }

namespace orthonav::score {

// What the estimator said at one frame time (estimates.csv:
// t_s,valid,lat_deg,lon_deg,alt_m,horiz_accuracy_m,source).
struct Estimate {
  double t_s = 0.0;
  bool valid = false;            // false: the estimator had no valid estimate (GPS_INPUT would stop)
  geo::LatLonAlt position;
  double horiz_accuracy_m = 0.0; // what would be sent as GPS_INPUT horiz_accuracy
  std::string source;            // what anchored it: "dr" (dead reckoning), "vo", "sat", "hint", "init"
};

struct StageTiming {
  std::string stage;
  double total_ms = 0.0;
  long calls = 0;
  double max_ms = 0.0;
};

struct RunTimings {
  double flight_duration_s = 0.0;
  double wall_s = 0.0;
  std::vector<StageTiming> stages;
};

struct FrameError {
  double t_s = 0.0;
  bool has_estimate = false;
  double error_m = 0.0;          // horizontal, when has_estimate
  double horiz_accuracy_m = 0.0;
  std::string source;
  geo::LatLon truth, estimate;
};

struct Score {
  int frames = 0;                // frames with truth
  double coverage = 0.0;         // share of those with a valid estimate
  double within_10m = 0.0, within_20m = 0.0, within_50m = 0.0;  // fractions of all frames (no estimate = miss)
  double median_m = 0.0, rmse_m = 0.0, max_m = 0.0;             // over frames with an estimate
  double calib_1x = 0.0, calib_2x = 0.0;  // share of estimated frames with error <= 1x / 2x reported accuracy
  std::optional<double> drift_m_per_km;   // error growth per km flown in dead-reckoned segments
  double distance_km = 0.0;
  double realtime_factor = 0.0;           // flight seconds per wall second (0 when unknown)
  RunTimings timings;
  std::vector<FrameError> per_frame;
};

// Matches each truth record to the estimate at the same time (within 1 ms; otherwise the
// nearest-in-time estimate not further than 0.5 s away, else "no estimate").
Score compute_score(const std::vector<Estimate>& estimates, const std::vector<dataset::TruthRecord>& truth,
                    const RunTimings& timings);

void write_estimates_csv(const std::filesystem::path& file, const std::vector<Estimate>& estimates);
std::vector<Estimate> read_estimates_csv(const std::filesystem::path& file);  // throws dataset::DatasetError
void write_timings_json(const std::filesystem::path& file, const RunTimings& timings);
RunTimings read_timings_json(const std::filesystem::path& file);

// Writes score.json, per_frame.csv, track.png (truth vs estimate over the map, coloured by error;
// map may be null) and error.png (error and reported accuracy over time) into dir.
void write_report(const std::filesystem::path& dir, const Score& score, const maps::GeoRaster* map,
                  const std::string& title);
// A few human lines: "frames 540, coverage 100.0 %, within 20 m 61.3 %, ..."
std::string summary_text(const Score& score);

}  // namespace orthonav::score
