// Nadir visual odometry: frame-to-frame horizontal displacement of the aircraft, from bucketed
// corners tracked with pyramidal Lucas-Kanade (forward-backward checked), de-rotated with the
// autopilot attitude, placed on the ground (flat, or a given terrain) and fitted robustly there.
// Where LK cannot follow (motion beyond its capture range, a sharp turn between low-rate frames) the
// same pair is re-acquired by matching ORB features, which need no motion prior.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "geo/camera_model.hpp"
#include "geo/attitude.hpp"
#include "vision/camera_geometry.hpp"

namespace orthonav::vision {

struct VoOptions {
  int max_width_px = 640;  // frames are processed at most this wide (speed; 3 fps motion is large anyway)
  int grid_cols = 10, grid_rows = 6;
  int per_cell = 6;                 // strongest corners kept per grid cell
  double min_corner_response = 2e-4;  // absolute min-eigenvalue floor (8-bit scale): below it is noise
  double corner_quality = 0.01;     // relative to the frame's strongest corner
  // Without a known motion (first pair, after a loss) LK starts from a phase-correlation shift of
  // frames this wide (0 disables); below this peak response the correlation is not trusted.
  int coarse_width_px = 256;
  double coarse_min_response = 0.05;
  int lk_window_px = 21;
  int lk_levels = 3;
  double fb_max_px = 0.8;           // forward-backward disagreement allowed (processing pixels)
  double ransac_px = 1.5;           // inlier threshold, in processing pixels at the nadir resolution
  int min_inliers = 20;
  double min_inlier_ratio = 0.35;
  double max_rotation_deg = 4.0;    // residual rotation after de-rotation: beyond = attitude inconsistent
  double max_scale_dev = 0.08;
  // Error terms the images cannot reveal: roll/pitch noise of each frame's attitude (shifts each
  // frame's ground points by height x error), heading error (turns the displacement), and the
  // relative error of the height above ground (scales it). Defaults: an autopilot AHRS reporting
  // 0.3 deg roll/pitch noise and a 2 deg heading error. A heading *bias* is common to all frames, so
  // the filter should carry a heading-error state rather than treat these as independent.
  double attitude_noise_rad = 0.005;
  double heading_sigma_rad = 0.035;
  double height_sigma_rel = 0.03;
  double cov_inflation = 2.0;       // residual term: tracks are not independent
  // Re-acquisition by feature matching when LK finds no consistent motion (0 features: off). ORB
  // (rotation invariant, binary), Lowe's ratio test; the same ground fit and gates follow.
  int reacquire_features = 1500;
  double reacquire_ratio = 0.8;
};

// Why a frame gave no displacement (kNone: it did).
enum class VoLoss {
  kNone,
  kFirstFrame,      // nothing to compare with yet (not a loss)
  kBadInput,        // unusable image, camera, attitude, height or time
  kNoTexture,       // the previous frame had no usable corners
  kFewTracks,       // LK (and re-acquisition) followed too few points
  kNoConsensus,     // tracks disagree: no one ground motion explains enough of them
  kInconsistent,    // one motion, but its rotation/scale contradict the attitude/height
};
const char* to_string(VoLoss loss);

struct VoFrame {
  double t_s = 0.0;
  cv::Mat image;  // as captured (grey or BGR), distorted
  geo::EulerRad attitude;
  double height_agl_m = 0.0;
  // The terrain around the nadir (heights below the camera, e.g. from a DEM): tracked points are
  // then placed on it, not on the plane at height_agl_m, so relief inside the frame does not scale
  // the displacement. Empty: flat ground.
  HeightBelow height_below = {};
  // 1-sigma error of attitude.yaw for this frame when the caller knows it (a corrected heading);
  // < 0: VoOptions::heading_sigma_rad.
  double heading_sigma_rad = -1.0;
  // 1-sigma error of attitude.roll/pitch (e.g. a filter's, smoother than one AHRS sample);
  // < 0: VoOptions::attitude_noise_rad.
  double attitude_sigma_rad = -1.0;
};

struct VoResult {
  double t0_s = 0.0, t1_s = 0.0;  // the interval the displacement covers
  bool valid = false;             // displacement usable
  bool tracking_lost = false;     // no usable motion this frame (first frame is not "lost")
  std::string reason;             // why not valid
  VoLoss loss = VoLoss::kNone;    // the same, as a category
  bool reacquired = false;        // the displacement came from feature matching, not LK
  Eigen::Vector2d displacement_ne_m = Eigen::Vector2d::Zero();  // aircraft, (north, east) over [t0, t1]
  Eigen::Matrix2d cov_ne_m2 = Eigen::Matrix2d::Identity() * 1e6;
  int corners = 0;                // detected in the previous frame
  int tracked = 0;                // survived LK + forward-backward
  int inliers = 0;
  double cell_coverage = 0.0;     // fraction of grid cells with at least one corner (texture spread)
  double keypoint_density = 0.0;  // corners per 10^4 processing pixels
  double residual_rms_m = 0.0;
  double rotation_residual_deg = 0.0, scale_residual = 1.0;
  double ms = 0.0;
};

class VisualOdometry {
 public:
  explicit VisualOdometry(const geo::CameraModel& camera, VoOptions options = {});
  // One frame in, the displacement since the previous frame out. Never throws.
  VoResult process(const VoFrame& frame);
  void reset();
  const VoOptions& options() const { return o_; }

 private:
  struct State;
  geo::CameraModel camera_;
  VoOptions o_;
  std::shared_ptr<State> s_;
};

}  // namespace orthonav::vision
