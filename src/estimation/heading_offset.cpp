#include "estimation/heading_offset.hpp"

#include <algorithm>
#include <cmath>

namespace orthonav::estimation {

HeadingOffsetEstimator::HeadingOffsetEstimator(HeadingOffsetConfig config)
    : c_(config), var_(config.initial_sigma_rad * config.initial_sigma_rad) {}

double HeadingOffsetEstimator::sigma_rad(double t_s) const {
  const double dt = have_time_ ? std::max(0.0, t_s - t_s_) : 0.0;
  return std::sqrt(var_ + c_.random_walk_rad_per_rts * c_.random_walk_rad_per_rts * dt);
}

bool HeadingOffsetEstimator::update(double t_s, double yaw_error_rad, double sigma_rad) {
  if (!std::isfinite(t_s) || !std::isfinite(yaw_error_rad) || !std::isfinite(sigma_rad) || sigma_rad < 0 ||
      std::abs(yaw_error_rad) > c_.max_abs_rad) {
    ++rejected_;
    return false;
  }
  // Predict (random walk), then a scalar update: z = offset + white noise + measurement noise.
  const double p = sigma_rad_sq(t_s);
  const double r = sigma_rad * sigma_rad + c_.white_sigma_rad * c_.white_sigma_rad;
  const double innovation = yaw_error_rad - offset_rad_;
  if (innovation * innovation > c_.gate_sigmas * c_.gate_sigmas * (p + r)) {
    ++rejected_;
    return false;
  }
  const double k = p / (p + r);
  offset_rad_ = std::clamp(offset_rad_ + k * innovation, -c_.max_abs_rad, c_.max_abs_rad);
  var_ = (1.0 - k) * p;
  if (!have_time_ || t_s > t_s_) t_s_ = t_s;
  have_time_ = true;
  ++updates_;
  return true;
}

void HeadingOffsetEstimator::restore(double t_s, double offset_rad, double sigma_rad) {
  if (!std::isfinite(t_s) || !std::isfinite(offset_rad) || !(sigma_rad > 0.0) || std::abs(offset_rad) > 0.5) return;
  offset_rad_ = offset_rad;
  var_ = sigma_rad * sigma_rad;
  t_s_ = t_s;
  have_time_ = true;
}

}  // namespace orthonav::estimation
