// The default (CPU) satellite matcher: orthorectify the frame north-up at map resolution, correlate
// structure (doubled-angle gradient orientation) against the map window coarse-to-fine, verify with
// independent patch matches and a RANSAC similarity, and turn residuals into an honest covariance.
#pragma once

#include <vector>

#include "vision/satellite_matcher.hpp"
#include "vision/structure.hpp"

namespace orthonav::vision {

struct CpuMatcherOptions {
  StructureOptions structure;
  // Resolution choice: the orthorectified frame is about this many pixels on its long side at the
  // coarse level, and the coarse search window at most max_search_px (coarser beyond).
  int coarse_template_px = 200;
  int max_search_px = 900;
  double fine_ratio = 2.0;  // coarse gsd / fine gsd (never finer than the map or the frame)
  double margin_m = 30.0;   // added to 3 sigma
  double max_search_radius_m = 2500.0;
  // Heading hypotheses around the given yaw, tried in order until one passes the coarse gates: 0,
  // -step, +step out to min_yaw_sweep_deg, then two steps apart (-9, +9, -15, +15 with the
  // defaults), out to the larger of min_yaw_sweep_deg and yaw_sweep_sigmas x the request's heading
  // sigma, never beyond max_yaw_sweep_deg. The structure correlation holds about +-2 deg of
  // rotation (measured: with 4 deg yaw error, {0, -3, 3} lifts cross-date hits from 74 % to 85 %);
  // beyond +-3 deg a hypothesis within 3 deg gets the coarse peak and the fine stage, which
  // measures the rotation, retries at it. 2 sigma, not 3: each heading costs a correlation, and the
  // rarer larger errors are the re-localization search's (its wide sweep, PipelineConfig).
  double yaw_step_deg = 3.0;
  double min_yaw_sweep_deg = 3.0;
  double yaw_sweep_sigmas = 2.0;
  double max_yaw_sweep_deg = 15.0;

  // Gates (measured on cross-date NAIP; see docs/vision.md).
  double min_frame_structure = 0.05;
  double min_map_valid_fraction = 0.3;
  double min_overlap = 0.6;
  double min_peak_score = 0.12;  // unrelated windows peak at <= 0.10
  double min_peak_to_sidelobe = 4.0;
  double min_uniqueness = 0.05;

  // Patch verification.
  int patch_grid_x = 4, patch_grid_y = 3;
  double patch_size_rel = 0.32;  // patch side / short side of the frame footprint
  double patch_min_structure = 0.03;
  double patch_min_score = 0.10;
  int min_inliers = 5;  // unrelated windows reach <= 4 of 12
  double min_inlier_fraction = 0.4;
  double ransac_threshold_m = 0.0;  // 0 = 1.5 fine pixels
  double max_rotation_deg = 6.0;
  double max_scale_dev = 0.10;
  double min_spread_rel = 0.18;   // inlier RMS spread / footprint short side

  // Covariance model: residual term x inflation + registration + map georeference error.
  double cov_inflation = 2.0;
  // Per-axis error of registering a seasonally changed frame on the map that the patch residuals do
  // not show (peak localisation under changed appearance), in fine pixels. Measured on the
  // simulator flights (docs/vision.md): fix errors 3.1 m per axis at 1.2 m fine pixels.
  double registration_sigma_px = 1.0;
  double map_georef_sigma_m = 1.5;
};

// The heading offsets (deg) a request with this heading sigma tries, in order.
std::vector<double> yaw_hypotheses_deg(const CpuMatcherOptions& o, double yaw_sigma_rad);

class CpuSatelliteMatcher final : public SatelliteMatcher {
 public:
  explicit CpuSatelliteMatcher(CpuMatcherOptions options = {}) : o_(std::move(options)) {}
  std::string name() const override { return "cpu-structure"; }
  SatelliteFix match(const MatchRequest& request, const maps::MapSource& map) override;
  const CpuMatcherOptions& options() const { return o_; }

 private:
  CpuMatcherOptions o_;
};

// The naive matcher a newcomer writes, kept as the yardstick: SIFT (4000) on the raw frame against
// the whole north-up window at map resolution, Lowe ratio 0.8, RANSAC homography (5 px), frame centre
// projected (then moved to the nadir point with the attitude, so errors compare like for like).
class NaiveSiftMatcher final : public SatelliteMatcher {
 public:
  int max_features = 4000;
  double ratio = 0.8;
  double ransac_px = 5.0;
  int min_inliers = 10;
  int max_window_px = 2500;
  std::string name() const override { return "naive-sift"; }
  SatelliteFix match(const MatchRequest& request, const maps::MapSource& map) override;
};

// Shared by the backends: the intrinsics scaled to the actual image size (a frame may arrive
// resized); false when the camera and image disagree in aspect or the request is unusable.
bool prepare_request(const MatchRequest& request, geo::CameraModel& camera, std::string& why);

}  // namespace orthonav::vision
