// Satellite (map) matching: one camera frame + the predicted position and its covariance, the
// autopilot attitude and the height above ground in; an absolute position fix of the aircraft at the
// frame time with a NE covariance, or "no fix" with a reason, out. Backends share this interface.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/attitude.hpp"
#include "geo/geo.hpp"
#include "maps/map_source.hpp"
#include "vision/camera_geometry.hpp"

namespace orthonav::vision {

struct MatchRequest {
  double t_frame_s = 0.0;  // capture time; copied onto the result
  cv::Mat image;           // as captured (grey or BGR), distorted
  geo::CameraModel camera;
  geo::EulerRad attitude;  // body-to-NED at t_frame
  double height_agl_m = 0.0;  // below the camera at `predicted`
  // The terrain around `predicted` (heights below the camera, e.g. from a DEM): the frame is then
  // orthorectified onto it, as the map was, so relief inside the frame does not distort it. Empty:
  // flat ground at height_agl_m. Called from the matching thread: it must be thread-safe.
  HeightBelow height_below = {};
  // 1-sigma roll/pitch error of the autopilot attitude: shifts the nadir point by height x error,
  // which no image evidence reveals, so it enters the fix covariance.
  double attitude_sigma_rad = 0.005;
  // 1-sigma error of the given yaw (heading bias and its noise): how wide a heading sweep the
  // backend tries; 0 = the backend's narrowest sweep.
  double yaw_sigma_rad = 0.0;
  geo::LatLon predicted;   // predicted aircraft position at t_frame
  Eigen::Matrix2d predicted_cov_ne_m2 = Eigen::Matrix2d::Identity() * 2500.0;  // (north, east) m^2
  // Re-localization: when > 0, search this radius (m) around `predicted` instead of 3 sigma.
  double search_radius_override_m = 0.0;
};

enum class NoFixReason {
  kNone = 0,          // a fix was produced
  kBadInput,          // empty/corrupt image, bad camera, height or attitude
  kNoMapCoverage,     // the search window has (almost) no imagery
  kLowStructure,      // the frame or the window has too little persistent structure to match
  kWeakPeak,          // best correlation too low
  kAmbiguous,         // a second, unrelated candidate scores nearly as well
  kGeometryRejected,  // patch consensus / geometry inconsistent with the prior
  kBackendError,      // the backend failed (model not loaded, inference error)
};
const char* to_string(NoFixReason r);

// Everything a caller may want to log or gate on; values are NaN/0 when a stage did not run.
struct MatchDiagnostics {
  std::string backend;
  double search_radius_m = 0.0;
  double coarse_gsd_m = 0.0, fine_gsd_m = 0.0;
  double peak_score = 0.0;        // normalised correlation of the best candidate
  double second_score = 0.0;      // best score outside the exclusion zone around it
  double uniqueness = 0.0;        // (peak - second) / (peak - surface mean): 0 ambiguous .. 1 unique
  double peak_to_sidelobe = 0.0;  // (peak - mean) / std of the surface outside the exclusion zone
  int patches_tried = 0, patches_inliers = 0;
  double inlier_spread_m = 0.0;   // RMS distance of inlier patches from their centroid
  double residual_rms_m = 0.0;
  double rotation_deg = 0.0;      // fitted rotation (map vs. orthorectified frame)
  int yaw_hypotheses = 0;         // headings tried: coarse correlations, plus one for a fine-stage retry
  int coarse_window_px = 0, fine_window_px = 0;  // side of the square map windows correlated (work size)
  std::int64_t source_px_read = 0;  // stored map pixels read to cut the windows (work size)
  std::int64_t frame_px = 0;        // camera pixels orthorectified (work size)
  double scale = 1.0;             // fitted scale (map vs. frame; 1 = height right)
  double offset_from_prior_m = 0.0;
  // Where the coarse stage's best peak put the aircraft, whether or not the gates accepted it: a
  // weak peak that keeps agreeing over consecutive keyframes is evidence (the pipeline votes on it).
  bool has_candidate = false;
  geo::LatLon candidate;
  double frame_structure = 0.0, map_structure = 0.0;  // mean structure weight in [0, 1]
  double ms_total = 0.0, ms_ortho = 0.0, ms_coarse = 0.0, ms_refine = 0.0;
};

struct SatelliteFix {
  double t_frame_s = 0.0;
  bool ok = false;
  NoFixReason reason = NoFixReason::kBadInput;
  std::string detail;  // human-readable reason / summary
  geo::LatLon position;  // aircraft (nadir point) at t_frame
  Eigen::Matrix2d cov_ne_m2 = Eigen::Matrix2d::Zero();  // (north, east) m^2
  MatchDiagnostics diag;
  // For pictures: correspondences (frame pixel -> map lat/lon) the fix rests on.
  std::vector<cv::Point2d> frame_px;
  std::vector<geo::LatLon> map_points;
};

class SatelliteMatcher {
 public:
  virtual ~SatelliteMatcher() = default;
  virtual std::string name() const = 0;
  // Thread-compatible: one call at a time per instance. Never throws.
  virtual SatelliteFix match(const MatchRequest& request, const maps::MapSource& map) = 0;
};

// Search radius (m) the request implies: override, or 3 sigma of the largest axis plus margin.
double search_radius_m(const MatchRequest& request, double margin_m);

}  // namespace orthonav::vision
