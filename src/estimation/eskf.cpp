// The filter's set-up and outputs: construction, initialisation, the drift budget and validity,
// the published output state and events. Intake (eskf_intake.cpp), fusion (eskf_fusion.cpp) and
// control (eskf_control.cpp) are split as EKF2 splits its concerns.
#include "estimation/eskf.hpp"

#include <algorithm>
#include <cmath>

#include "estimation/chi_square.hpp"
#include "estimation/eskf_internal.hpp"

namespace orthonav::estimation::eskf {

using namespace detail;

const char* to_string(EventType e) {
  switch (e) {
    case EventType::kAligned: return "aligned";
    case EventType::kFixRejected: return "fix_rejected";
    case EventType::kPositionReset: return "position_reset";
    case EventType::kReanchor: return "reanchor";
    case EventType::kHintOverride: return "hint_override";
    case EventType::kDriftApproaching: return "drift_approaching";
    case EventType::kDriftExceeded: return "drift_exceeded";
    case EventType::kDriftRecovered: return "drift_recovered";
    case EventType::kSourceTimeout: return "source_timeout";
    case EventType::kEstimateInvalid: return "estimate_invalid";
    case EventType::kEstimateValid: return "estimate_valid";
    case EventType::kMeasurementTooLate: return "measurement_too_late";
    case EventType::kCovarianceRepaired: return "covariance_repaired";
    case EventType::kAttitudeRealigned: return "attitude_realigned";
    case EventType::kHeadingReanchor: return "heading_reanchor";
  }
  return "?";
}


Eskf::Eskf(EskfConfig config) : config_(config), predictor_(config.output) {
  thresholds_[static_cast<int>(AidKind::kStartupFix)] = make_thresholds(config_.sat.aid, 2);
  thresholds_[static_cast<int>(AidKind::kAttitude)] = make_thresholds(config_.attitude.aid, 3);
  thresholds_[static_cast<int>(AidKind::kAltitude)] = make_thresholds(config_.altitude.aid, 1);
  thresholds_[static_cast<int>(AidKind::kVisualOdometry)] = make_thresholds(config_.vo.aid, 2);
  thresholds_[static_cast<int>(AidKind::kSatellite)] = make_thresholds(config_.sat.aid, 2);
  thresholds_[static_cast<int>(AidKind::kHint)] = make_thresholds(config_.hint.aid, 2);
  thresholds_[static_cast<int>(AidKind::kHeading)] = make_thresholds(config_.heading.aid, 1);
  reanchor_threshold_ = chi2_quantile(2.0 * (std::max(2, config_.integrity.reanchor_consistent_fixes) - 1),
                                      config_.integrity.reanchor_consistency_probability);
  events_.reset(kEventCapacity);
  queued_outcomes_.reset(2 * static_cast<size_t>(std::max(4, config_.max_pending_records)));
  const int every = std::max(1, config_.checkpoint_every);
  imu_capacity_ =
      static_cast<size_t>(std::ceil(std::max(0.1, config_.history_s) * std::max(10.0, config_.max_imu_rate_hz))) +
      2 * static_cast<size_t>(every) + 8;
  checkpoint_slots_ = imu_capacity_ / static_cast<size_t>(every) + 2;
  imu_.reset(imu_capacity_);
  checkpoints_.reset(checkpoint_slots_, every);
  log_.reset(static_cast<size_t>(std::max(16, config_.max_log_records)));
  pending_.reset(static_cast<size_t>(std::max(4, config_.max_pending_records)));
  held_.reset(static_cast<size_t>(std::max(4, config_.max_pending_records)));
}

const AidSourceConfig& Eskf::aid_config(AidKind k) const {
  switch (k) {
    case AidKind::kAttitude: return config_.attitude.aid;
    case AidKind::kAltitude: return config_.altitude.aid;
    case AidKind::kVisualOdometry: return config_.vo.aid;
    case AidKind::kHint: return config_.hint.aid;
    case AidKind::kHeading: return config_.heading.aid;
    case AidKind::kStartupFix:
    case AidKind::kSatellite:
    case AidKind::kCount: break;
  }
  return config_.sat.aid;
}

// ---------------------------------------------------------------------------------------------
// Initialisation and IMU

void Eskf::initialize(const InitialFix& fix) {
  if (!geo::is_valid(fix.position) || !std::isfinite(fix.t_s) || !finite3(fix.v_ned_mps)) {
    ++counters_.inputs_dropped;
    return;
  }
  frame_.emplace(fix.position);
  alt_origin_m_ = fix.position.alt_m;
  core_ = Core{};
  core_.t_s = fix.t_s;
  core_.x.v_ned_mps = fix.v_ned_mps;
  if (fix.accel_bias_mps2 && fix.accel_bias_mps2->allFinite() && fix.accel_bias_mps2->norm() < 5.0)
    core_.x.b_accel_mps2 = *fix.accel_bias_mps2;
  if (fix.gyro_bias_radps && fix.gyro_bias_radps->allFinite() && fix.gyro_bias_radps->norm() < 0.5)
    core_.x.b_gyro_radps = *fix.gyro_bias_radps;
  // sigma_h_m is read in the DRMS convention of horiz_accuracy: per axis sigma_h / sqrt(2).
  const double sh = std::isfinite(fix.sigma_h_m) && fix.sigma_h_m > 0.0 ? fix.sigma_h_m : 50.0;
  const double sv = std::isfinite(fix.sigma_v_mps) && fix.sigma_v_mps > 0.0 ? fix.sigma_v_mps : 5.0;
  const double rp = config_.init_sigma_roll_pitch_rad;
  const double ba = config_.imu.accel_bias_initial_sigma_mps2, bg = config_.imu.gyro_bias_initial_sigma_radps;
  AugVector d = AugVector::Zero();
  d.segment<3>(err::kP.offset) << 0.5 * sh * sh, 0.5 * sh * sh, config_.init_sigma_alt_m * config_.init_sigma_alt_m;
  d.segment<3>(err::kV.offset).setConstant(sv * sv);
  d.segment<3>(err::kTheta.offset) << rp * rp, rp * rp, 3.0 * 3.0;
  d.segment<3>(err::kBa.offset).setConstant(ba * ba);
  d.segment<3>(err::kBg.offset).setConstant(bg * bg);
  double by_sigma = config_.heading_bias.initial_sigma_rad;
  if (fix.ahrs_yaw_bias_rad && std::isfinite(*fix.ahrs_yaw_bias_rad) && std::abs(*fix.ahrs_yaw_bias_rad) < 0.5) {
    core_.x.b_ahrs_yaw_rad = *fix.ahrs_yaw_bias_rad;
    if (fix.ahrs_yaw_bias_sigma_rad && *fix.ahrs_yaw_bias_sigma_rad > 0.0 && *fix.ahrs_yaw_bias_sigma_rad < by_sigma)
      by_sigma = *fix.ahrs_yaw_bias_sigma_rad;
  }
  d(err::kBy.offset) = by_sigma * by_sigma;
  double k_sigma = config_.vo_scale.initial_sigma;
  if (fix.vo_scale && std::isfinite(*fix.vo_scale) && std::abs(*fix.vo_scale - 1.0) < 0.2) {
    core_.x.k_vo = *fix.vo_scale;
    if (fix.vo_scale_sigma && *fix.vo_scale_sigma > 0.0 && *fix.vo_scale_sigma < k_sigma) k_sigma = *fix.vo_scale_sigma;
  }
  d(err::kK.offset) = k_sigma * k_sigma;
  double tilt_sigma = config_.camera_tilt.initial_sigma_rad;
  if (fix.camera_tilt_rad && fix.camera_tilt_rad->allFinite() && fix.camera_tilt_rad->cwiseAbs().maxCoeff() < 0.1) {
    core_.x.b_cam_tilt_rad = *fix.camera_tilt_rad;
    if (fix.camera_tilt_sigma_rad && *fix.camera_tilt_sigma_rad > 0.0 && *fix.camera_tilt_sigma_rad < tilt_sigma)
      tilt_sigma = *fix.camera_tilt_sigma_rad;
  }
  d.segment<2>(err::kCt.offset).setConstant(tilt_sigma * tilt_sigma);
  // The AHRS tilt error starts in its stationary distribution (also after a restart: it forgets in
  // tau, shorter than a reboot plus re-alignment is worth keeping it for).
  d.segment<2>(err::kAt.offset).setConstant(config_.ahrs_tilt.sigma_rad * config_.ahrs_tilt.sigma_rad);
  // A pinned offset (initial sigma 0: the camera config's offset taken as exact) stays pinned.
  double t_cam_sigma = config_.camera_time.initial_sigma_s;
  if (t_cam_sigma > 0.0 && fix.camera_time_offset_s && std::isfinite(*fix.camera_time_offset_s) &&
      std::abs(*fix.camera_time_offset_s) < 0.5) {
    core_.x.t_cam_s = *fix.camera_time_offset_s;
    if (fix.camera_time_offset_sigma_s && *fix.camera_time_offset_sigma_s > 0.0 &&
        *fix.camera_time_offset_sigma_s < t_cam_sigma)
      t_cam_sigma = *fix.camera_time_offset_sigma_s;
  }
  d(err::kTc.offset) = t_cam_sigma * t_cam_sigma;
  core_.p = d.asDiagonal();
  AidSourceStatus& s = core_.aid[static_cast<int>(AidKind::kStartupFix)];
  aid_on_received(s, fix.t_s);
  aid_on_outcome(s, config_.sat.aid, fix.t_s, FusionOutcome::kFused);

  imu_.reset(imu_capacity_);
  log_.reset(static_cast<size_t>(std::max(16, config_.max_log_records)));
  pending_.reset(static_cast<size_t>(std::max(4, config_.max_pending_records)));
  held_.reset(static_cast<size_t>(std::max(4, config_.max_pending_records)));
  queued_outcomes_.clear();  // what was queued is gone with the queues
  checkpoints_.reset(checkpoint_slots_, checkpoints_.every());
  ImuRecord start;
  start.t_s = fix.t_s;
  core_.epoch = imu_.push(start);
  core_.imu = start;
  checkpoints_.store(core_.epoch, core_);
  t_last_input_s_ = fix.t_s;
  drift_ = DriftStatus{};
  last_valid_ = false;
  after_live_change();
}

double Eskf::ahrs_yaw_bias_sigma_rad() const {
  return std::sqrt(std::max(0.0, core_.p(err::kBy.offset, err::kBy.offset)));
}

double Eskf::camera_time_offset_sigma_s() const {
  return std::sqrt(std::max(0.0, core_.p(err::kTc.offset, err::kTc.offset)));
}

double Eskf::vo_scale_sigma() const { return std::sqrt(std::max(0.0, core_.p(err::kK.offset, err::kK.offset))); }

namespace {

// The 1-sigma of a two-element state: the square roots of its diagonal.
Eigen::Vector2d sigma_of(const AugCov& p, Slice s) {
  return p.diagonal().segment<2>(s.offset).cwiseMax(0.0).cwiseSqrt();
}

}  // namespace

Eigen::Vector2d Eskf::camera_tilt_sigma_rad() const { return sigma_of(core_.p, err::kCt); }

Eigen::Vector2d Eskf::ahrs_tilt_sigma_rad() const { return sigma_of(core_.p, err::kAt); }

double Eskf::tilt_sigma_given_ahrs_rad() const {
  constexpr int T = err::kTheta.offset, A = err::kAt.offset;
  Eigen::Matrix2d p_tt = core_.p.block<2, 2>(T, T);
  const Eigen::Matrix2d p_aa = core_.p.block<2, 2>(A, A);
  // Schur complement P_tt - P_ta P_aa^-1 P_at; skipped while the AHRS tilt is no state (P_aa ~ 0).
  if (p_aa.trace() > 1e-14) {
    const Eigen::Matrix2d p_ta = core_.p.block<2, 2>(T, A);
    p_tt -= p_ta * p_aa.ldlt().solve(p_ta.transpose());
  }
  return std::sqrt(std::max({p_tt(0, 0), p_tt(1, 1), 0.0}));
}

// ---------------------------------------------------------------------------------------------
// Outputs

void Eskf::after_live_change() {
  const double sigma_h = std::sqrt(std::max(0.0, p_ne_cov().trace()));
  const OutputConfig& oc = config_.output;
  drift_.sigma_h_m = sigma_h;
  drift_.budget_m = oc.drift_budget_m;
  drift_.fraction = oc.drift_budget_m > 0.0 ? sigma_h / oc.drift_budget_m : 0.0;
  if (!drift_.force_matching && drift_.fraction >= oc.drift_warn_fraction) {
    drift_.force_matching = true;
    emit(core_.t_s, EventType::kDriftApproaching, AidKind::kCount, sigma_h);
  } else if (drift_.force_matching && drift_.fraction < oc.drift_clear_fraction) {
    drift_.force_matching = false;
    drift_.exceeded = false;
    emit(core_.t_s, EventType::kDriftRecovered, AidKind::kCount, sigma_h);
  }
  if (!drift_.exceeded && drift_.fraction >= 1.0) {
    drift_.exceeded = true;
    emit(core_.t_s, EventType::kDriftExceeded, AidKind::kCount, sigma_h);
  }
  const bool valid = std::isfinite(sigma_h) && sigma_h <= oc.invalid_sigma_m && core_.x.p_ned_m.allFinite();
  if (valid != last_valid_) {
    emit(core_.t_s, valid ? EventType::kEstimateValid : EventType::kEstimateInvalid, AidKind::kCount,
         valid ? 0.0 : static_cast<double>(InvalidReason::kSigmaTooLarge));
    last_valid_ = valid;
  }
  publish();
}

void Eskf::publish() {
  if (!initialized()) return;
  PublishedState s;
  s.initialized = true;
  s.numerical_ok = core_.x.p_ned_m.allFinite() && core_.x.v_ned_mps.allFinite() && core_.p.allFinite();
  s.t_s = core_.t_s;
  s.t_last_input_s = t_last_input_s_;
  s.x = core_.x;
  s.has_imu = core_.aligned && core_.imu.has_sample;
  s.gyro_radps = core_.imu.gyro_radps;
  s.accel_mps2 = core_.imu.accel_mps2;
  static_assert(err::kV.offset == err::kP.end(), "the published [p; v] block is contiguous");
  s.p_pv = core_.p.block<6, 6>(err::kP.offset, err::kP.offset);
  s.accel_noise_density = config_.imu.accel_noise_density_mps2_per_rthz;
  s.anchors.startup_s = aid(AidKind::kStartupFix).time_last_fused_s;
  s.anchors.sat_fused_s = aid(AidKind::kSatellite).time_last_fused_s;
  s.anchors.vo_fused_s = aid(AidKind::kVisualOdometry).time_last_fused_s;
  s.anchors.hint_fused_s = aid(AidKind::kHint).time_last_fused_s;
  s.anchors.vo_active = aid(AidKind::kVisualOdometry).state == AidState::kActive;
  s.anchors.matching_throttled = throttled_;
  s.force_matching = drift_.force_matching;
  s.origin = frame_->origin();
  predictor_.publish(s);
}

void Eskf::emit(double t_s, EventType type, AidKind source, double value, const Eigen::Vector2d& delta) {
  FilterEvent e;
  e.t_s = t_s;
  e.type = type;
  e.source = source;
  e.value = value;
  e.delta_ne_m = delta;
  if (!events_.push(e)) ++counters_.events_dropped;  // full: the oldest went
}

size_t Eskf::poll_events(std::vector<FilterEvent>& out) { return events_.take(out); }

size_t Eskf::history_memory_bytes() const {
  return imu_.memory_bytes() + checkpoints_.memory_bytes() + log_.memory_bytes() + pending_.memory_bytes() +
         held_.memory_bytes();
}
}  // namespace orthonav::estimation::eskf
