#include "estimation/eskf.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "estimation/chi_square.hpp"
#include "estimation/eskf_measurements.hpp"
#include "estimation/eskf_update.hpp"

namespace orthonav::estimation::eskf {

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
  }
  return "?";
}

namespace {

constexpr size_t kEventCapacity = 128;
constexpr double kCloneTimeToleranceS = 1e-6;

bool finite3(const Eigen::Vector3d& v) { return v.allFinite(); }

// A stated 2x2 covariance made usable: symmetric, finite, eigenvalues >= min_sigma^2.
bool sanitize_cov2(Eigen::Matrix2d& r, double min_sigma_m) {
  if (!r.allFinite()) return false;
  r = 0.5 * (r + r.transpose());
  if (!(r(0, 0) > 0.0) || !(r(1, 1) > 0.0) || r.determinant() <= 0.0) return false;
  const double half_trace = 0.5 * (r(0, 0) + r(1, 1)), half_diff = 0.5 * (r(0, 0) - r(1, 1));
  const double lambda_min = half_trace - std::sqrt(half_diff * half_diff + r(0, 1) * r(0, 1));
  const double floor = min_sigma_m * min_sigma_m;
  if (lambda_min < floor) r += (floor - lambda_min) * Eigen::Matrix2d::Identity();
  return true;
}

// Noise variance for a scalar measurement whose error has a part that does not average out (baro
// drift, a map's registration error): never let the posterior variance of the observed quantity go
// below floor^2. Deweighting the measurement keeps every correlation consistent (adding variance
// afterwards would turn a constant error into fresh white noise).
double floor_noise(double prior_var, double r_var, double floor_sigma) {
  const double f2 = floor_sigma * floor_sigma;
  if (!(prior_var > f2 * (1.0 + 1e-9))) return 1e12 * std::max(1.0, f2);  // already at the floor: no information
  return std::max(r_var, prior_var * f2 / (prior_var - f2));
}

void zero_rows_cols(AugCov& p, int offset, int size) {
  p.middleRows(offset, size).setZero();
  p.middleCols(offset, size).setZero();
}

}  // namespace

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
  events_.resize(kEventCapacity);
  const int every = std::max(1, config_.checkpoint_every);
  imu_capacity_ =
      static_cast<size_t>(std::ceil(std::max(0.1, config_.history_s) * std::max(10.0, config_.max_imu_rate_hz))) +
      2 * static_cast<size_t>(every) + 8;
  checkpoint_slots_ = imu_capacity_ / static_cast<size_t>(every) + 2;
  imu_.reset(imu_capacity_);
  checkpoints_.reset(checkpoint_slots_, every);
  log_.reset(static_cast<size_t>(std::max(16, config_.max_log_records)));
  pending_.reset(static_cast<size_t>(std::max(4, config_.max_pending_records)));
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
  core_.p = d.asDiagonal();
  AidSourceStatus& s = core_.aid[static_cast<int>(AidKind::kStartupFix)];
  aid_on_received(s, fix.t_s);
  aid_on_outcome(s, config_.sat.aid, fix.t_s, FusionOutcome::kFused);

  imu_.reset(imu_capacity_);
  log_.reset(static_cast<size_t>(std::max(16, config_.max_log_records)));
  pending_.reset(static_cast<size_t>(std::max(4, config_.max_pending_records)));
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

bool Eskf::on_imu(double t_s, const Eigen::Vector3d& gyro_radps, const Eigen::Vector3d& accel_mps2) {
  if (!initialized() || !std::isfinite(t_s) || !finite3(gyro_radps) || !finite3(accel_mps2) ||
      gyro_radps.cwiseAbs().maxCoeff() > 100.0 || accel_mps2.cwiseAbs().maxCoeff() > 1000.0) {
    ++counters_.imu_dropped;
    return false;
  }
  // Strictly after the current epoch; equal time only to supply the sample of an epoch without one.
  if (t_s < core_.t_s || (t_s == core_.t_s && core_.imu.has_sample)) {
    ++counters_.imu_dropped;
    return false;
  }
  ++counters_.imu_samples;
  ImuRecord rec;
  rec.t_s = t_s;
  rec.gyro_radps = gyro_radps;
  rec.accel_mps2 = accel_mps2;
  rec.has_sample = true;
  advance(rec);
  return true;
}

void Eskf::step(Core& c, const ImuRecord& next) const {
  const double dt = next.t_s - c.t_s;
  if (dt > 0.0) {
    if (c.aligned && c.imu.has_sample && dt <= config_.max_imu_step_s) {
      // Covariance first: F is evaluated at the state before the step.
      propagate_covariance(c.p, c.x, c.imu.gyro_radps, c.imu.accel_mps2, dt, config_.imu, config_.heading_bias);
      c.x = propagate_nominal(c.x, c.imu.gyro_radps, c.imu.accel_mps2, dt);
    } else {
      c.x = propagate_gap_nominal(c.x, dt);
      propagate_gap_covariance(c.p, dt, config_.gap, config_.heading_bias);
    }
  }
  c.t_s = next.t_s;
  c.imu = next;
  for (int k = 0; k < kAidCount; ++k) aid_check_timeout(c.aid[k], aid_config(static_cast<AidKind>(k)), c.t_s);
}

void Eskf::advance(const ImuRecord& rec) {
  // Measurements stamped before this sample belong to the epoch being left.
  flush_pending(rec.t_s, false);
  std::array<AidState, kAidCount> before{};
  for (int k = 0; k < kAidCount; ++k) before[k] = core_.aid[k].state;
  if (rec.t_s - core_.t_s > config_.max_imu_step_s || !rec.has_sample) ++counters_.imu_gaps;
  const int64_t seq = imu_.push(rec);
  step(core_, rec);
  core_.epoch = seq;
  if (checkpoints_.due(seq)) {
    checkpoints_.store(seq, core_);
    prune();
  }
  t_last_input_s_ = std::max(t_last_input_s_, rec.t_s);
  flush_pending(rec.t_s, true);
  for (int k = 0; k < kAidCount; ++k) {
    if (before[k] != AidState::kTimedOut && core_.aid[k].state == AidState::kTimedOut) {
      emit(core_.t_s, EventType::kSourceTimeout, static_cast<AidKind>(k));
    }
  }
  after_live_change();
}

void Eskf::prune() {
  // The oldest checkpoint whose IMU epochs are all still held bounds what a replay can reach.
  const int every = checkpoints_.every();
  int64_t e = imu_.oldest();
  e += (every - e % every) % every;
  log_.prune_before(e);
}

// ---------------------------------------------------------------------------------------------
// Measurement intake

FusionOutcome Eskf::submit(MeasurementRecord r) {
  if (!initialized()) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  r.seq = next_seq_++;
  r.processed = false;
  r.outcome = FusionOutcome::kNone;
  t_last_input_s_ = std::max(t_last_input_s_, r.t_s);
  if (r.t_s > core_.t_s) {
    if (r.t_s - core_.t_s > config_.imu_wait_s) {
      // No IMU for a long while: the measurement drives the clock (gap model) so it is not held forever.
      ImuRecord clock;
      clock.t_s = r.t_s;
      advance(clock);
    } else {
      if (pending_.full()) {
        ++counters_.queue_overflow;
        return FusionOutcome::kRejectedInvalid;
      }
      r.epoch = std::numeric_limits<int64_t>::max();  // sorted by time among the pending
      pending_.insert(r);
      return FusionOutcome::kQueued;
    }
  }
  const int64_t epoch = imu_.floor_epoch(r.t_s);
  int64_t cp_epoch = -1;
  if (core_.t_s - r.t_s > config_.history_s || epoch < 0 || !checkpoints_.at_or_before(epoch, &cp_epoch) ||
      !imu_.contains(cp_epoch)) {
    ++counters_.too_late;
    emit(r.t_s, EventType::kMeasurementTooLate, AidKind::kCount, core_.t_s - r.t_s);
    return FusionOutcome::kRejectedTooLate;
  }
  r.epoch = epoch;
  if (log_.full()) log_.drop_oldest();
  const size_t idx = log_.insert(r);
  if (idx + 1 == log_.size() && epoch == core_.epoch) {
    apply(core_, log_[idx]);  // on time: the replay would do exactly this
  } else {
    replay_from(epoch);
  }
  after_live_change();
  const MeasurementRecord* done = log_.find_seq(r.seq);
  return done ? done->outcome : FusionOutcome::kNone;
}

void Eskf::flush_pending(double t_limit_s, bool inclusive) {
  while (pending_.size() > 0) {
    MeasurementRecord r = pending_[0];
    if (inclusive ? r.t_s > t_limit_s : r.t_s >= t_limit_s) break;
    pending_.drop_oldest();
    r.epoch = core_.epoch;
    if (log_.full()) log_.drop_oldest();
    const size_t idx = log_.insert(r);
    if (idx + 1 == log_.size()) {
      apply(core_, log_[idx]);
    } else {
      replay_from(core_.epoch);
    }
  }
}

void Eskf::replay_from(int64_t epoch) {
  int64_t cp = -1;
  const Core* start = checkpoints_.at_or_before(epoch, &cp);
  if (!start) return;  // submit() checked; cannot happen
  in_replay_ = true;
  core_ = *start;
  size_t i = log_.first_at_or_after(cp);
  auto apply_epoch = [&](int64_t e) {
    while (i < log_.size() && log_[i].epoch == e) apply(core_, log_[i++]);
  };
  apply_epoch(cp);
  const int64_t newest = imu_.newest();
  for (int64_t e = cp + 1; e <= newest; ++e) {
    step(core_, imu_.at(e));
    core_.epoch = e;
    if (checkpoints_.due(e)) checkpoints_.store(e, core_);
    apply_epoch(e);
  }
  in_replay_ = false;
  const auto steps = static_cast<uint64_t>(newest - cp);
  ++counters_.replays;
  counters_.replay_steps += steps;
  counters_.max_replay_steps = std::max(counters_.max_replay_steps, steps);
}

FusionOutcome Eskf::fuse_attitude(double t_s, const geo::EulerRad& rpy) {
  if (!std::isfinite(t_s) || !std::isfinite(rpy.roll) || !std::isfinite(rpy.pitch) || !std::isfinite(rpy.yaw) ||
      std::abs(rpy.pitch) > 0.5 * std::numbers::pi + 1e-9 || std::abs(rpy.roll) > 2.0 * std::numbers::pi || std::abs(rpy.yaw) > 4.0 * std::numbers::pi) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kAttitude;
  r.t_s = t_s;
  r.z << geo::wrap_pi(rpy.roll), rpy.pitch, geo::wrap_pi(rpy.yaw);
  return submit(r);
}

FusionOutcome Eskf::fuse_altitude(double t_s, double alt_m) {
  if (!std::isfinite(t_s) || !std::isfinite(alt_m) || std::abs(alt_m) > 1e5) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kAltitude;
  r.t_s = t_s;
  r.z(0) = alt_m;
  return submit(r);
}

FusionOutcome Eskf::fuse_satellite(double t_s, const geo::LatLon& position, const Eigen::Matrix2d& cov_ne_m2) {
  Eigen::Matrix2d r_ne = cov_ne_m2;
  if (!std::isfinite(t_s) || !geo::is_valid(position) || !sanitize_cov2(r_ne, config_.sat.min_sigma_m)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kSatellite;
  r.t_s = t_s;
  r.z << position.lat_deg, position.lon_deg, 1.0;  // z(2) = 1: geodetic, converted at fusion
  r.r = r_ne;
  return submit(r);
}

FusionOutcome Eskf::fuse_position_ne(double t_s, const Eigen::Vector2d& p_ne_m, const Eigen::Matrix2d& cov_ne_m2) {
  Eigen::Matrix2d r_ne = cov_ne_m2;
  if (!std::isfinite(t_s) || !p_ne_m.allFinite() || !sanitize_cov2(r_ne, config_.sat.min_sigma_m)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kSatellite;
  r.t_s = t_s;
  r.z << p_ne_m, 0.0;  // z(2) = 0: already local NE metres
  r.r = r_ne;
  return submit(r);
}

FusionOutcome Eskf::fuse_vo(double t0_s, double t1_s, const Eigen::Vector2d& d_ne_m,
                            const Eigen::Matrix2d& cov_ne_m2) {
  Eigen::Matrix2d r_ne = cov_ne_m2;
  if (!std::isfinite(t0_s) || !std::isfinite(t1_s) || !(t1_s > t0_s) || !d_ne_m.allFinite() ||
      !sanitize_cov2(r_ne, config_.vo.min_sigma_m)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  if (!initialized()) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  // The interval must start at a clone; create it now if t0 is still within the history.
  bool have_clone = false;
  for (const CloneSlot& c : core_.clones) have_clone |= c.active && std::abs(c.t_s - t0_s) <= kCloneTimeToleranceS;
  for (size_t i = 0; i < log_.size() && !have_clone; ++i) {
    have_clone = log_[i].kind == RecordKind::kClone && std::abs(log_[i].t_s - t0_s) <= kCloneTimeToleranceS;
  }
  for (size_t i = 0; i < pending_.size() && !have_clone; ++i) {
    have_clone = pending_[i].kind == RecordKind::kClone && std::abs(pending_[i].t_s - t0_s) <= kCloneTimeToleranceS;
  }
  if (!have_clone) mark_frame(t0_s);
  MeasurementRecord r;
  r.kind = RecordKind::kVisualOdometry;
  r.t_s = t1_s;
  r.t0_s = t0_s;
  r.z << d_ne_m, 0.0;
  r.r = r_ne;
  return submit(r);
}

FusionOutcome Eskf::fuse_hint(double t_s, const geo::LatLon& position, double sigma_h_m) {
  if (!std::isfinite(t_s) || !geo::is_valid(position)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  const double s = std::isfinite(sigma_h_m) && sigma_h_m > 0.0 ? sigma_h_m : config_.hint.default_sigma_m;
  MeasurementRecord r;
  r.kind = RecordKind::kHint;
  r.t_s = t_s;
  r.z << position.lat_deg, position.lon_deg, 1.0;
  r.r = 0.5 * s * s * Eigen::Matrix2d::Identity();  // DRMS -> per axis
  return submit(r);
}

FusionOutcome Eskf::fuse_heading(double t_s, double yaw_rad, double sigma_rad) {
  if (!std::isfinite(t_s) || !std::isfinite(yaw_rad) || std::abs(yaw_rad) > 4.0 * std::numbers::pi ||
      !std::isfinite(sigma_rad) || !(sigma_rad > 0.0) || sigma_rad > 0.5) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kHeading;
  r.t_s = t_s;
  r.z << geo::wrap_pi(yaw_rad), 0.0, 0.0;
  const double sigma = std::max(sigma_rad, config_.heading.min_sigma_rad);
  r.r(0, 0) = sigma * sigma;
  return submit(r);
}

double Eskf::ahrs_yaw_bias_sigma_rad() const {
  return std::sqrt(std::max(0.0, core_.p(err::kBy.offset, err::kBy.offset)));
}

FusionOutcome Eskf::mark_frame(double t_s) {
  if (!std::isfinite(t_s)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kClone;
  r.t_s = t_s;
  return submit(r);
}

void Eskf::set_matching_throttled(bool throttled) {
  throttled_ = throttled;
  publish();
}

// ---------------------------------------------------------------------------------------------
// Fusion (the same code on time and in replays)

void Eskf::apply(Core& c, MeasurementRecord& r) {
  const bool first = !r.processed;
  r.processed = true;
  FusionOutcome o = FusionOutcome::kNone;
  switch (r.kind) {
    case RecordKind::kAttitude: o = apply_attitude(c, r, first); break;
    case RecordKind::kAltitude: o = apply_altitude(c, r); break;
    case RecordKind::kVisualOdometry: o = apply_vo(c, r); break;
    case RecordKind::kSatellite: o = apply_position(c, r, AidKind::kSatellite, first); break;
    case RecordKind::kHint: o = apply_position(c, r, AidKind::kHint, first); break;
    case RecordKind::kClone: apply_clone(c, r); o = FusionOutcome::kFused; break;
    case RecordKind::kHeading: o = apply_heading(c, r); break;
  }
  r.outcome = o;
}

template <int M>
FusionOutcome Eskf::kalman_update(Core& c, AidKind kind, const Eigen::Matrix<double, M, 1>& y,
                                  const Eigen::Matrix<double, M, kAugSize>& h, const Eigen::Matrix<double, M, M>& r,
                                  const Eigen::Matrix<double, M, 1>& z_record, double t_s, bool gate,
                                  Eigen::Vector2d* correction_ne) {
  AidSourceStatus& s = c.aid[static_cast<int>(kind)];
  const AidSourceConfig& cfg = aid_config(kind);
  const AidThresholds& thr = thresholds(kind);
  aid_on_received(s, t_s);
  const Eigen::Matrix<double, M, M> r_used = s.noise_scale * r;
  const double gate_threshold = gate ? thr.gate : std::numeric_limits<double>::infinity();
  const UpdateResult<M> u = eskf::kalman_update<M>(c.p, y, h, r_used, gate_threshold);
  if (!u.ok) {
    aid_on_outcome(s, cfg, t_s, FusionOutcome::kRejectedModel);
    return FusionOutcome::kRejectedModel;
  }
  {
    const Eigen::Matrix<double, M, 1> rd = r_used.diagonal(), sd = u.s.diagonal();
    aid_record(s, M, z_record.data(), rd.data(), y.data(), sd.data(), u.nis, gate ? thr.gate : 0.0);
  }
  if (u.gated_out) return FusionOutcome::kRejectedGate;  // the caller records the final outcome
  inject_correction(c.x, c.clones, c.p, u.dx);
  repair_covariance(c);
  aid_adapt_noise(s, cfg, thr, u.nis);
  aid_on_outcome(s, cfg, t_s, FusionOutcome::kFused);
  if (correction_ne) *correction_ne = u.dx.template head<2>();
  return FusionOutcome::kFused;
}

void Eskf::repair_covariance(Core& c) const {
  symmetrize(c.p);
  bool repaired = false;
  if (!c.p.allFinite()) {
    // Cannot happen with validated inputs; recover with a wide but usable covariance.
    AugVector d = AugVector::Zero();
    d.segment<3>(err::kP.offset).setConstant(1e4);
    d.segment<3>(err::kV.offset).setConstant(25.0);
    d.segment<3>(err::kTheta.offset).setConstant(0.01);
    d.segment<3>(err::kBa.offset).setConstant(config_.imu.accel_bias_initial_sigma_mps2 *
                                               config_.imu.accel_bias_initial_sigma_mps2);
    d.segment<3>(err::kBg.offset).setConstant(config_.imu.gyro_bias_initial_sigma_radps *
                                              config_.imu.gyro_bias_initial_sigma_radps);
    d(err::kBy.offset) = config_.heading_bias.initial_sigma_rad * config_.heading_bias.initial_sigma_rad;
    c.p = d.asDiagonal();
    for (CloneSlot& s : c.clones) s.active = false;
    repaired = true;
  }
  for (int i = 0; i < err::kSize; ++i) {
    if (!(c.p(i, i) >= config_.integrity.min_variance)) {
      c.p(i, i) = config_.integrity.min_variance;
      repaired = true;
    }
  }
  for (int k = 0; k < kMaxClones; ++k) {
    const Slice sl = clone_slice(k);
    if (!c.clones[k].active) {
      zero_rows_cols(c.p, sl.offset, sl.size);
      continue;
    }
    for (int i = sl.offset; i < sl.end(); ++i) {
      if (!(c.p(i, i) >= config_.integrity.min_variance)) {
        c.p(i, i) = config_.integrity.min_variance;
        repaired = true;
      }
    }
  }
  if (repaired) ++c.n_cov_repairs;
}

Eigen::Vector2d Eskf::to_ne(const Core& c, double lat_deg, double lon_deg) const {
  // At the aircraft's own height: the tangent-plane NE of a vertical line varies with height.
  const double alt = altitude_h(c.x, alt_origin_m_);
  return frame_->to_ned({lat_deg, lon_deg, alt}).head<2>();
}

FusionOutcome Eskf::apply_attitude(Core& c, const MeasurementRecord& r, bool first) {
  const geo::EulerRad z{r.z(0), r.z(1), r.z(2)};
  const AttitudeAidConfig& a = config_.attitude;
  const Vector3d sigma(a.sigma_roll_pitch_rad, a.sigma_roll_pitch_rad, a.sigma_yaw_rad);
  AidSourceStatus& s = c.aid[static_cast<int>(AidKind::kAttitude)];
  // (Re-)alignment: the AHRS attitude less the heading bias becomes the nominal attitude, and the
  // attitude error is the AHRS noise plus, in yaw, the bias's error: dtheta = E (n_rpy - e_z db_yaw),
  // so its covariance is E diag(sigma^2) E^T + e_z P_bb e_z^T and its correlations those of -db_yaw.
  auto align = [&] {
    geo::EulerRad zt = z;
    zt.yaw = geo::wrap_pi(z.yaw - c.x.b_ahrs_yaw_rad);
    c.x.q_body_to_ned = geo::quat_from_euler(zt);
    const Eigen::Matrix3d e = euler_to_global_rotation(zt);
    constexpr int T = err::kTheta.offset, B = err::kBy.offset;
    zero_rows_cols(c.p, T, 3);
    const Eigen::Vector3d e_yaw = e.col(2);
    const AugVector p_b = c.p.col(B);
    c.p.middleRows<3>(T) = -e_yaw * p_b.transpose();
    c.p.middleCols<3>(T) = c.p.middleRows<3>(T).transpose();
    c.p.block<3, 3>(T, T) = e * sigma.cwiseAbs2().asDiagonal() * e.transpose() + p_b(B) * e_yaw * e_yaw.transpose();
    aid_on_received(s, r.t_s);
    aid_on_outcome(s, a.aid, r.t_s, FusionOutcome::kFused);
  };
  if (!c.aligned) {
    align();
    c.aligned = true;
    if (first) emit(r.t_s, EventType::kAligned, AidKind::kAttitude);
    return FusionOutcome::kFused;
  }
  const Linearized<3> lin = attitude_model(c.x, z, sigma);
  if (!lin.ok) {
    aid_on_received(s, r.t_s);
    aid_on_outcome(s, a.aid, r.t_s, FusionOutcome::kRejectedModel);
    return FusionOutcome::kRejectedModel;
  }
  // A large innovation that the covariance still explains (after an IMU gap the aircraft may have
  // rolled through a turn unseen) is beyond the small-angle model: one linear update would turn a
  // roll-and-yaw error into a wrong pitch. Re-align on the AHRS instead, as at start-up.
  if (a.realign_innovation_rad > 0.0 && lin.y.norm() > a.realign_innovation_rad) {
    const Eigen::Matrix3d s_cov = lin.h * c.p * lin.h.transpose() + lin.r;
    const double d2 = lin.y.dot(s_cov.ldlt().solve(lin.y));
    if (std::isfinite(d2) && d2 <= thresholds(AidKind::kAttitude).gate) {
      align();
      emit(r.t_s, EventType::kAttitudeRealigned, AidKind::kAttitude, lin.y.norm());
      return FusionOutcome::kReset;
    }
  }
  FusionOutcome o = kalman_update<3>(c, AidKind::kAttitude, lin.y, lin.h, lin.r, r.z, r.t_s, a.aid.gate_enabled);
  if (o == FusionOutcome::kRejectedGate) aid_on_outcome(s, a.aid, r.t_s, o);
  return o;
}

FusionOutcome Eskf::apply_altitude(Core& c, const MeasurementRecord& r) {
  const AltitudeAidConfig& a = config_.altitude;
  Linearized<1> lin = altitude_model(c.x, r.z(0), alt_origin_m_, a.sigma_m);
  if (a.floor_sigma_m > 0.0) lin.r(0, 0) = floor_noise(lin.h * c.p * lin.h.transpose(), lin.r(0, 0), a.floor_sigma_m);
  const Eigen::Matrix<double, 1, 1> z(r.z(0));
  FusionOutcome o = kalman_update<1>(c, AidKind::kAltitude, lin.y, lin.h, lin.r, z, r.t_s, a.aid.gate_enabled);
  if (o == FusionOutcome::kRejectedGate) aid_on_outcome(c.aid[static_cast<int>(AidKind::kAltitude)], a.aid, r.t_s, o);
  return o;
}

FusionOutcome Eskf::apply_heading(Core& c, const MeasurementRecord& r) {
  const HeadingAidConfig& a = config_.heading;
  AidSourceStatus& s = c.aid[static_cast<int>(AidKind::kHeading)];
  const Linearized<1> lin = heading_model(c.x, r.z(0), std::sqrt(r.r(0, 0)));
  if (!c.aligned || !lin.ok) {
    aid_on_received(s, r.t_s);
    aid_on_outcome(s, a.aid, r.t_s, FusionOutcome::kRejectedModel);
    return FusionOutcome::kRejectedModel;
  }
  const Eigen::Matrix<double, 1, 1> z(r.z(0));
  FusionOutcome o = kalman_update<1>(c, AidKind::kHeading, lin.y, lin.h, lin.r, z, r.t_s, a.aid.gate_enabled);
  if (o == FusionOutcome::kRejectedGate) aid_on_outcome(s, a.aid, r.t_s, o);
  return o;
}

FusionOutcome Eskf::apply_vo(Core& c, const MeasurementRecord& r) {
  int slot = -1;
  for (int k = 0; k < kMaxClones; ++k) {
    if (c.clones[k].active && std::abs(c.clones[k].t_s - r.t0_s) <= kCloneTimeToleranceS) slot = k;
  }
  AidSourceStatus& s = c.aid[static_cast<int>(AidKind::kVisualOdometry)];
  if (slot < 0) {
    aid_on_received(s, r.t_s);
    aid_on_outcome(s, config_.vo.aid, r.t_s, FusionOutcome::kRejectedNoClone);
    return FusionOutcome::kRejectedNoClone;
  }
  const Eigen::Vector2d z = r.z.head<2>();
  const Linearized<2> lin = vo_displacement_model(c.x, c.clones, slot, z, r.r, r.t_s - c.t_s);
  FusionOutcome o =
      kalman_update<2>(c, AidKind::kVisualOdometry, lin.y, lin.h, lin.r, z, r.t_s, config_.vo.aid.gate_enabled);
  if (o == FusionOutcome::kRejectedGate) aid_on_outcome(s, config_.vo.aid, r.t_s, o);
  return o;
}

void Eskf::apply_clone(Core& c, const MeasurementRecord& r) const {
  for (const CloneSlot& s : c.clones) {
    if (s.active && std::abs(s.t_s - r.t_s) <= kCloneTimeToleranceS) return;  // already cloned
  }
  int slot = 0;
  for (int k = 0; k < kMaxClones; ++k) {
    if (!c.clones[k].active) {
      slot = k;
      break;
    }
    if (c.clones[k].t_s < c.clones[slot].t_s) slot = k;  // all busy: replace the oldest
  }
  const Slice sl = clone_slice(slot);
  const double tau = r.t_s - c.t_s;
  zero_rows_cols(c.p, sl.offset, sl.size);
  // c = p_ne + tau v_ne: the clone's covariance rows are J P, its own block J P J^T.
  const Eigen::Matrix<double, kCloneDim, kAugSize> j = clone_jacobian(tau);
  const Eigen::Matrix<double, kCloneDim, kAugSize> jp = j * c.p;
  c.p.middleRows<kCloneDim>(sl.offset) = jp;
  c.p.middleCols<kCloneDim>(sl.offset) = jp.transpose();
  c.p.block<kCloneDim, kCloneDim>(sl.offset, sl.offset) = jp * j.transpose();
  c.clones[slot].active = true;
  c.clones[slot].t_s = r.t_s;
  c.clones[slot].p_ne_m = position_ne_h(c.x, tau);
}

void Eskf::reset_position(Core& c, const Eigen::Vector2d& z_ne, const Eigen::Matrix2d& r_ne, double tau_s) const {
  // PX4-style reset: the horizontal position becomes the measurement, its covariance the
  // measurement's, correlations are dropped; clones described the old position and go too.
  c.x.p_ned_m.head<2>() = z_ne - tau_s * c.x.v_ned_mps.head<2>();
  zero_rows_cols(c.p, err::kP.offset, 2);
  c.p.block<2, 2>(err::kP.offset, err::kP.offset) = r_ne;
  for (int k = 0; k < kMaxClones; ++k) {
    c.clones[k].active = false;
    zero_rows_cols(c.p, clone_slice(k).offset, kCloneDim);
  }
  const double vv = config_.integrity.reanchor_velocity_sigma_mps * config_.integrity.reanchor_velocity_sigma_mps;
  for (int i = err::kV.offset; i < err::kV.offset + 2; ++i) c.p(i, i) = std::max(c.p(i, i), vv);
  repair_covariance(c);
}

bool Eskf::reanchor_check(Core& c, const Eigen::Vector2d& y, const Eigen::Matrix2d& r_ne, double t_s) const {
  const IntegrityConfig& ic = config_.integrity;
  const double max_var = ic.reanchor_max_fix_sigma_m * ic.reanchor_max_fix_sigma_m;
  if (std::max(r_ne(0, 0), r_ne(1, 1)) > max_var) return false;  // only precise fixes may re-anchor
  // Remember this rejection (newest last), forget those outside the window.
  const int cap = static_cast<int>(c.rejected.size());
  if (c.n_rejected == cap) {
    std::rotate(c.rejected.begin(), c.rejected.begin() + 1, c.rejected.end());
    --c.n_rejected;
  }
  RejectedFix& f = c.rejected[c.n_rejected++];
  f.t_s = t_s;
  f.y = y;
  f.c = r_ne + c.p.block<2, 2>(err::kP.offset, err::kP.offset);
  int first = 0;
  while (first < c.n_rejected && c.rejected[first].t_s < t_s - ic.reanchor_window_s) ++first;
  const int n = std::max(2, ic.reanchor_consistent_fixes);
  if (c.n_rejected - first < n) return false;
  if (c.n_reanchors >= ic.reanchor_max_count || t_s - c.time_last_reanchor_s < ic.reanchor_min_interval_s) {
    return false;
  }
  // Do the last n innovations agree on one offset? Information-weighted mean, then chi-square
  // of the residuals with 2 (n - 1) dof. Random false matches do not; a filter that is off does.
  Eigen::Matrix2d info = Eigen::Matrix2d::Zero();
  Eigen::Vector2d info_y = Eigen::Vector2d::Zero();
  for (int i = c.n_rejected - n; i < c.n_rejected; ++i) {
    const Eigen::Matrix2d ci = c.rejected[i].c.inverse();
    info += ci;
    info_y += ci * c.rejected[i].y;
  }
  const Eigen::Vector2d mean = info.ldlt().solve(info_y);
  double chi2 = 0.0;
  for (int i = c.n_rejected - n; i < c.n_rejected; ++i) {
    const Eigen::Vector2d d = c.rejected[i].y - mean;
    chi2 += d.dot(c.rejected[i].c.ldlt().solve(d));
  }
  if (!(chi2 <= reanchor_threshold_)) return false;
  c.n_rejected = 0;
  return true;
}

FusionOutcome Eskf::apply_position(Core& c, const MeasurementRecord& r, AidKind kind, bool first) {
  const bool geodetic = r.z(2) != 0.0;
  const Eigen::Vector2d z = geodetic ? to_ne(c, r.z(0), r.z(1)) : Eigen::Vector2d(r.z.head<2>());
  const double tau = r.t_s - c.t_s;
  Linearized<2> lin = position_ne_model(c.x, z, r.r, tau);
  const double floor_m = kind == AidKind::kSatellite ? config_.sat.floor_sigma_m : 0.0;
  if (floor_m > 0.0) {
    for (int i = 0; i < 2; ++i) {
      const double prior_var = lin.h.row(i) * c.p * lin.h.row(i).transpose();
      const double r_old = lin.r(i, i);
      lin.r(i, i) = floor_noise(prior_var, r_old, floor_m);
      // Keep the stated correlation between the axes (scaled with the deweighting).
      lin.r(i, 1 - i) *= std::sqrt(lin.r(i, i) / r_old);
      lin.r(1 - i, i) = lin.r(i, 1 - i);
    }
  }
  const AidSourceConfig& cfg = aid_config(kind);
  AidSourceStatus& s = c.aid[static_cast<int>(kind)];
  Eigen::Vector2d corr = Eigen::Vector2d::Zero();
  const FusionOutcome o = kalman_update<2>(c, kind, lin.y, lin.h, lin.r, z, r.t_s, cfg.gate_enabled, &corr);
  if (o == FusionOutcome::kFused) {
    if (kind == AidKind::kSatellite) c.n_rejected = 0;
    if (corr.norm() > config_.integrity.reset_event_m) {
      // A large accepted correction (the filter's P was large: re-anchoring after a gap).
      ++c.n_position_resets;
      if (first) emit(r.t_s, EventType::kPositionReset, kind, corr.norm(), corr);
    }
    return o;
  }
  if (o != FusionOutcome::kRejectedGate) return o;
  const Eigen::Vector2d before = c.x.p_ned_m.head<2>();
  if (kind == AidKind::kSatellite) {
    if (first) emit(r.t_s, EventType::kFixRejected, kind, s.test_ratio);
    if (reanchor_check(c, lin.y, r.r * s.noise_scale, r.t_s)) {
      reset_position(c, z, r.r * s.noise_scale, tau);
      ++c.n_reanchors;
      c.time_last_reanchor_s = r.t_s;
      aid_on_outcome(s, cfg, r.t_s, FusionOutcome::kReset);
      const Eigen::Vector2d delta = c.x.p_ned_m.head<2>() - before;
      if (first) emit(r.t_s, EventType::kReanchor, kind, delta.norm(), delta);
      return FusionOutcome::kReset;
    }
  } else if (kind == AidKind::kHint &&
             r.t_s - c.aid[static_cast<int>(AidKind::kSatellite)].time_last_fused_s > config_.hint.override_after_s) {
    // The operator knows better than a filter that has had no satellite fix for a while.
    reset_position(c, z, r.r, tau);
    aid_on_outcome(s, cfg, r.t_s, FusionOutcome::kReset);
    const Eigen::Vector2d delta = c.x.p_ned_m.head<2>() - before;
    if (first) emit(r.t_s, EventType::kHintOverride, kind, delta.norm(), delta);
    return FusionOutcome::kReset;
  }
  aid_on_outcome(s, cfg, r.t_s, FusionOutcome::kRejectedGate);
  return FusionOutcome::kRejectedGate;
}

// ---------------------------------------------------------------------------------------------
// Outputs

void Eskf::after_live_change() {
  const double sigma_h = std::sqrt(std::max(0.0, core_.p(0, 0) + core_.p(1, 1)));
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
  s.p_pv = core_.p.topLeftCorner<6, 6>();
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
  if (events_count_ == events_.size()) {
    events_head_ = (events_head_ + 1) % events_.size();  // full: the oldest goes
    --events_count_;
    ++counters_.events_dropped;
  }
  events_[(events_head_ + events_count_) % events_.size()] = e;
  ++events_count_;
}

size_t Eskf::poll_events(std::vector<FilterEvent>& out) {
  const size_t n = events_count_;
  for (size_t i = 0; i < n; ++i) out.push_back(events_[(events_head_ + i) % events_.size()]);
  events_head_ = events_count_ = 0;
  return n;
}

size_t Eskf::history_memory_bytes() const {
  return imu_.memory_bytes() + checkpoints_.memory_bytes() + log_.memory_bytes() + pending_.memory_bytes();
}

}  // namespace orthonav::estimation::eskf
