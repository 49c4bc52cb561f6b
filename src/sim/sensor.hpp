// The camera's image chain after the optics: exposure motion blur, lens blur, vignetting, auto-
// exposure drift and steps, white-balance drift, shot + read noise, 8-bit output; and the radiance of
// a view into cloud. A function of simulated time and frame index only (seeded).
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace orthonav::sim {

struct SensorParams {
  double exposure_s = 0.003;            // shutter open time (global shutter)
  double optics_blur_sigma_px = 0.5;    // lens/demosaic softness
  double vignetting_at_corner = 0.25;   // relative fall-off at the image corner (cos^4-like)
  double shot_noise_electrons_per_dn = 40.0;  // photo-electrons per digital number: variance = DN / this
  double read_noise_dn = 1.5;
  double gain_drift_log_amplitude = 0.08;     // slow auto-exposure wander (natural-log gain)
  double gain_step_rate_per_s = 1.0 / 40.0;   // occasional AE re-adjustments (steps)
  double gain_step_log_range = 0.15;          // each step sets a new offset in [-range, range]
  double white_balance_drift = 0.03;          // per-channel slow gain wander
  int jpeg_quality = 90;

  // No blur, noise, gain changes or vignetting (renderer geometry tests).
  static SensorParams ideal();
};

class SensorModel {
 public:
  SensorModel(const SensorParams& params, cv::Size image_size, double duration_s, uint64_t seed);

  // Natural-log exposure gain at time t (drift + steps).
  double log_gain(double t_s) const;
  // Radiance (CV_32FC3, 0..255) to the 8-bit BGR image the camera delivers at time t. `blur_px`:
  // image motion of the scene centre during the exposure.
  cv::Mat expose(const cv::Mat& radiance_bgr, double t_s, const Eigen::Vector2d& blur_px, int frame_index) const;
  // Radiance of a view into cloud: bright, almost textureless.
  cv::Mat cloud_radiance(int frame_index) const;
  const SensorParams& params() const { return params_; }

 private:
  struct Wave {
    double amplitude, omega_radps, phase_rad;
  };
  SensorParams params_;
  cv::Size size_;
  uint64_t seed_;
  cv::Mat vignette_;  // CV_32FC1
  std::vector<Wave> gain_waves_;
  std::vector<Wave> wb_waves_[3];
  std::vector<std::pair<double, double>> gain_steps_;  // (time, new log offset)
};

// Normalised linear motion-blur kernel for an image motion of `blur_px` (1x1 identity when tiny).
cv::Mat motion_blur_kernel(const Eigen::Vector2d& blur_px);

}  // namespace orthonav::sim
