// Replays a recorded or simulated flight through an estimator in time order, as the service would
// see it live, timing each stage; then scores the estimates against the dataset's ground truth,
// which is read only after the estimator has finished.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dataset/dataset.hpp"
#include "estimation/sensor_datasheet.hpp"
#include "maps/dem.hpp"
#include "maps/map_source.hpp"
#include "pipeline/nav_pipeline.hpp"
#include "pipeline/navigator.hpp"
#include "score/score.hpp"

namespace orthonav::replay {

struct RunResult {
  std::vector<score::Estimate> estimates;  // one per frame, at the frame time
  score::RunTimings timings;
  long frames_unreadable = 0;  // images that failed to decode (counted, logged, skipped)
};

// Feeds IMU, autopilot attitude/altitude and frames to `navigator` in time order. Never reads truth.
RunResult run(const dataset::Dataset& dataset, pipeline::Navigator& navigator);

enum class EstimatorKind {
  kFull,           // ESKF + visual odometry + satellite matching (the product)
  kDeadReckoning,  // the IMU dead-reckoning baseline, for comparison
};

struct ReplayOptions {
  std::string map_override;   // --map; empty = the dataset's flight.yaml map
  std::string dem_override;   // --dem; empty = the dataset's flight.yaml dem (if any)
  std::string title;          // report title (attribution appended by callers)
  EstimatorKind estimator = EstimatorKind::kFull;
  bool compare_naive = false; // also run the naive SIFT matcher on each normal keyframe (not fused)
  std::optional<estimation::SensorDatasheet> sensors;  // --sensors; none: the built-in datasheet
};

// The naive baseline against the real matcher on the same keyframes (same requests).
struct BaselineComparison {
  int keyframes = 0;
  int ours_fixes = 0, ours_false = 0;
  int naive_fixes = 0, naive_false = 0;
  double ours_median_error_m = 0.0, naive_median_error_m = 0.0;
  double ours_ms_mean = 0.0, naive_ms_mean = 0.0;
};

// How the satellite fixes the pipeline produced compare with truth (issue figures: hit rate, false fixes).
struct FixSummary {
  int matches_tried = 0;
  int fixes = 0;            // matcher said "fix"
  int fused = 0;            // the filter accepted it
  int voted = 0;            // of the fixes: from agreeing weak peaks (no single match passed)
  int false_fixes = 0;      // fixes more than 30 m from truth
  int false_fused = 0;      // ... that the filter accepted anyway
  double median_error_m = 0.0, p95_error_m = 0.0, max_error_m = 0.0;
  int relocalization_requests = 0;
  int searches = 0, reanchored = 0;            // re-localization searches, and those that ended in a fix
  double reanchor_median_s = 0.0, reanchor_max_s = 0.0;  // search start -> re-anchoring fix delivered
  long budget_deferred = 0, budget_capped = 0;  // keyframes put off / searches capped by the match budget
  long texture_rejected = 0;  // keyframes failed without matching (too little texture in the frame)
  long yaw_hypotheses = 0;           // coarse headings correlated over all matches
  std::optional<BaselineComparison> baseline;
};

// Visual odometry over the replay (frames with a camera attitude and height).
struct VoSummary {
  long frames = 0, valid = 0, reacquired = 0, lost = 0, fused = 0;
  long tilt_from_filter = 0, tilt_from_autopilot = 0;  // where VO's roll/pitch came from
  // The filter's camera tilt off the configured mount at the end (about body x, y) and its 1-sigma, deg.
  double camera_tilt_roll_deg = 0.0, camera_tilt_pitch_deg = 0.0;
  double camera_tilt_roll_sigma_deg = 0.0, camera_tilt_pitch_sigma_deg = 0.0;
  // The filter's estimate of the autopilot's slow roll/pitch error (reported minus true) at the end, deg.
  double ahrs_tilt_roll_deg = 0.0, ahrs_tilt_pitch_deg = 0.0;
  double ahrs_tilt_roll_sigma_deg = 0.0, ahrs_tilt_pitch_sigma_deg = 0.0;
  double camera_time_offset_ms = 0.0, camera_time_offset_sigma_ms = 0.0;  // exposure minus frame stamp
};

struct ReplayReport {
  score::Score score;
  std::filesystem::path out_dir;
  bool has_truth = false;
  long frames_unreadable = 0;
  std::string estimator_name;
  std::optional<FixSummary> fixes;  // when the estimator matched against a map
  std::optional<VoSummary> vo;      // when the estimator ran the pipeline
};

// The `orthonav replay` job: load, run the default estimator, write estimates.csv, timings.json
// and, when truth exists, the score report into out_dir.
ReplayReport replay_dataset(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir,
                            const ReplayOptions& options);

// The full pipeline for a dataset (map may be null: VO + IMU only).
std::unique_ptr<pipeline::NavPipeline> make_pipeline(const dataset::Dataset& dataset,
                                                     std::shared_ptr<const maps::MapSource> map,
                                                     bool compare_naive = false,
                                                     std::shared_ptr<const maps::Dem> dem = nullptr,
                                                     const std::optional<estimation::SensorDatasheet>& sensors = std::nullopt);

// One markdown table row of a report (scripts/vision_flights.sh collects them), and its header.
std::string table_header();
std::string table_row(const std::string& name, const ReplayReport& report);

}  // namespace orthonav::replay
