// Visual odometry alone over a recorded image sequence, scored against the sequence's own GPS
// (issue #5: VO on the real geotagged photo sequence, drift per distance). Without an autopilot
// attitude (a folder of survey photos has none) the camera is taken as level and its heading is
// chained from the rotation VO measures between frames; the track is then compared with the truth
// after a least-squares similarity (or rigid, when the heading and height are known) alignment.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "dataset/dataset.hpp"
#include "vision/visual_odometry.hpp"

namespace orthonav::replay {

struct VoCheckOptions {
  // Height above ground at the first frame; later frames add their altitude change. Unset: the
  // frames' altitude minus the flight's ground elevation (simulated or recorded flights).
  std::optional<double> first_height_agl_m;
  vision::VoOptions vo;  // rotation/scale gates are widened when the heading is chained
};

struct VoCheckResult {
  int frames = 0;
  int valid = 0;             // frame pairs with a usable displacement
  int lost = 0;              // bridged at the last velocity
  int reacquired = 0;        // of the valid pairs: found by feature matching after LK failed
  std::map<std::string, int> losses;  // lost pairs by cause (vision::to_string(VoLoss))
  bool heading_chained = false;
  double vo_ms_mean = 0.0, vo_ms_max = 0.0;
  double path_length_m = 0.0;  // of the truth
  // After aligning the VO track on the truth (similarity when heading_chained, else rigid):
  double fitted_scale = 1.0, fitted_rotation_deg = 0.0;
  double ate_rms_m = 0.0;      // absolute trajectory error
  double final_error_m = 0.0;
  double drift_percent = 0.0;  // final error / path length
  // Without any alignment, only anchored at the first frame (what dead reckoning on VO would give,
  // heading bias included); only meaningful when the heading is not chained.
  double anchored_final_error_m = 0.0, anchored_drift_percent = 0.0;
  // The same per tracked segment (runs of frames VO followed without a loss, >= 4 frames), each
  // aligned on its own: how fast VO drifts while it tracks, independent of how losses are bridged.
  int segments = 0;
  double segment_length_m = 0.0;       // total truth length inside the segments
  double segment_drift_percent = 0.0;  // sum of segment end errors / segment_length_m
  double segment_scale_min = 0.0, segment_scale_max = 0.0;
  std::string note;            // what was assumed
  std::vector<Eigen::Vector2d> vo_en_m, truth_en_m;  // per frame, for plots and tests
};

// Throws dataset::DatasetError when the dataset has no truth or too few frames.
VoCheckResult check_vo(const dataset::Dataset& dataset, const std::vector<dataset::TruthRecord>& truth,
                       const VoCheckOptions& options = {});

}  // namespace orthonav::replay
