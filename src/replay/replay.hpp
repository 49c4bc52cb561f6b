// Replays a recorded or simulated flight through an estimator in time order, as the service would
// see it live, timing each stage; then scores the estimates against the dataset's ground truth,
// which is read only after the estimator has finished.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "dataset/dataset.hpp"
#include "estimation/estimator.hpp"
#include "score/score.hpp"

namespace orthonav::replay {

struct RunResult {
  std::vector<score::Estimate> estimates;  // one per frame, at the frame time
  score::RunTimings timings;
  long frames_unreadable = 0;  // images that failed to decode (counted, logged, skipped)
};

// Feeds IMU, autopilot attitude/altitude and frames to `estimator` in time order. Never reads truth.
RunResult run(const dataset::Dataset& dataset, estimation::Estimator& estimator);

struct ReplayOptions {
  std::string map_override;   // --map; empty = the dataset's flight.yaml map
  std::string title;          // report title (attribution appended by callers)
};

struct ReplayReport {
  score::Score score;
  std::filesystem::path out_dir;
  bool has_truth = false;
  long frames_unreadable = 0;
};

// The `orthonav replay` job: load, run the default estimator, write estimates.csv, timings.json
// and, when truth exists, the score report into out_dir.
ReplayReport replay_dataset(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir,
                            const ReplayOptions& options);

// The estimator `replay` and `demo` use today.
std::unique_ptr<estimation::Estimator> make_default_estimator();

}  // namespace orthonav::replay
