#include "estimation/dead_reckoning.hpp"

#include <cmath>

#include "geo/attitude.hpp"

namespace orthonav::estimation {

namespace {
bool finite(const Eigen::Vector3d& v) { return v.allFinite(); }
}  // namespace

DeadReckoningEstimator::DeadReckoningEstimator(DeadReckoningConfig config) : config_(config) {}

void DeadReckoningEstimator::initialize(const InitialFix& fix) {
  fix_ = fix;
  frame_.emplace(fix.position);
  state_ = NavState{};
  state_.v_ned_mps = fix.v_ned_mps;
  t_state_s_ = fix.t_s;
  last_imu_.reset();
  gap_sigma_m_ = 0.0;
}

void DeadReckoningEstimator::on_imu(const ImuInput& imu) {
  if (!frame_ || !std::isfinite(imu.t_s) || !finite(imu.gyro_radps) || !finite(imu.accel_mps2) ||
      imu.t_s < t_state_s_) {
    ++dropped_;
    return;
  }
  // Each sample holds over the interval that follows it, as the mechanisation assumes.
  if (last_imu_) {
    const double dt = imu.t_s - t_state_s_;
    if (dt > config_.max_imu_gap_s) {
      state_.p_ned_m += state_.v_ned_mps * dt;
      // Constant velocity over a gap ignores the real acceleration too: budget 4x the accel error.
      constexpr double kGapAccelFactor = 4.0;
      gap_sigma_m_ = std::hypot(gap_sigma_m_, 0.5 * kGapAccelFactor * config_.accel_error_mps2 * dt * dt);
    } else if (dt > 0.0) {
      state_ = strapdown_step(state_, last_imu_->gyro_radps, last_imu_->accel_mps2, dt);
    }
  }
  t_state_s_ = imu.t_s;
  last_imu_ = imu;
}

void DeadReckoningEstimator::on_attitude(const AttitudeInput& att) {
  if (!frame_ || !std::isfinite(att.roll_rad) || !std::isfinite(att.pitch_rad) || !std::isfinite(att.yaw_rad)) {
    ++dropped_;
    return;
  }
  // The autopilot's AHRS is corrected by its own gravity reference; ours would only drift.
  state_.q_body_to_ned = geo::quat_from_euler({att.roll_rad, att.pitch_rad, att.yaw_rad});
}

void DeadReckoningEstimator::on_altitude(const AltitudeInput& alt) {
  if (!frame_ || !std::isfinite(alt.alt_m)) {
    ++dropped_;
    return;
  }
  // Barometric height pins the vertical channel, which pure inertial integration cannot hold.
  const double down_m = -(alt.alt_m - fix_.position.alt_m);
  state_.p_ned_m.z() = down_m;
  state_.v_ned_mps.z() *= 0.5;
}

double DeadReckoningEstimator::sigma_h_at(double t_s) const {
  // Per axis: initial position + initial velocity * t + accel error * t^2/2; combined over 2 axes.
  const double t = std::max(0.0, t_s - fix_.t_s);
  const double axis_sigma0 = fix_.sigma_h_m / std::sqrt(2.0);
  const double axis = std::sqrt(axis_sigma0 * axis_sigma0 + std::pow(fix_.sigma_v_mps * t, 2) +
                                std::pow(0.5 * config_.accel_error_mps2 * t * t, 2));
  return std::hypot(std::sqrt(2.0) * axis, gap_sigma_m_);
}

NavEstimate DeadReckoningEstimator::estimate_at(double t_s) const {
  NavEstimate e;
  e.t_s = t_s;
  if (!frame_) return e;
  const double dt = std::max(0.0, t_s - t_state_s_);
  Eigen::Vector3d p = state_.p_ned_m + state_.v_ned_mps * dt;
  e.position = frame_->from_ned(p);
  e.v_ned_mps = state_.v_ned_mps;
  e.horiz_sigma_m = sigma_h_at(t_s);
  e.source = t_s - fix_.t_s < 1.0 ? "init" : "dr";
  e.valid = e.horiz_sigma_m <= config_.invalid_sigma_m && geo::is_valid(e.position);
  return e;
}

}  // namespace orthonav::estimation
