// Measurement intake and history: IMU samples advance the filter, measurements are validated,
// queued when ahead of the IMU, fused at their own time (late ones by rewinding to a checkpoint and
// replaying the IMU and later measurements), so a delayed satellite fix is fused exactly.
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "estimation/eskf.hpp"
#include "estimation/eskf_internal.hpp"

namespace orthonav::estimation::eskf {

using namespace detail;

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

Eigen::Quaterniond Eskf::q_body_to_ned_at(double t_s) const {
  if (!core_.aligned || !core_.imu.has_sample || !std::isfinite(t_s)) return core_.x.q_body_to_ned;
  const double dt = std::clamp(t_s - core_.t_s, -config_.max_imu_step_s, config_.max_imu_step_s);
  return (core_.x.q_body_to_ned * geo::quat_exp((core_.imu.gyro_radps - core_.x.b_gyro_radps) * dt)).normalized();
}

void Eskf::step(Core& c, const ImuRecord& next) const {
  const double dt = next.t_s - c.t_s;
  if (dt > 0.0) {
    if (c.aligned && c.imu.has_sample && dt <= config_.max_imu_step_s) {
      // Covariance first: F is evaluated at the state before the step.
      propagate_covariance(c.p, c.x, c.imu.gyro_radps, c.imu.accel_mps2, dt, config_.imu, config_.heading_bias,
                           config_.vo_scale, config_.camera_tilt, config_.ahrs_tilt, config_.camera_time);
      c.x = propagate_nominal(c.x, c.imu.gyro_radps, c.imu.accel_mps2, dt);
    } else {
      c.x = propagate_gap_nominal(c.x, dt);
      propagate_gap_covariance(c.p, dt, config_.gap, config_.heading_bias, config_.vo_scale, config_.camera_tilt,
                               config_.ahrs_tilt, config_.camera_time);
    }
    decay_ahrs_tilt(c.x, config_.ahrs_tilt, dt);
  }
  c.t_s = next.t_s;
  c.imu = next;
  if (next.has_sample) {
    const double tau = config_.camera_time.rate_smoothing_s;
    const double alpha = c.has_smoothed_gyro && tau > 0.0 && dt > 0.0 ? 1.0 - std::exp(-dt / tau) : 1.0;
    c.smoothed_gyro_radps += alpha * (next.gyro_radps - c.smoothed_gyro_radps);
    c.has_smoothed_gyro = true;
  }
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
  release_held();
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
  r.queued = false;
  r.outcome = FusionOutcome::kNone;
  t_last_input_s_ = std::max(t_last_input_s_, r.t_s);
  if (r.t_s - core_.t_s > config_.imu_wait_s) {
    // No IMU for a long while: the measurement drives the clock (gap model) so it is not held forever.
    ImuRecord clock;
    clock.t_s = r.t_s;
    advance(clock);
  }
  if (waits_for_rate(r) && r.t_s + config_.camera_time.rate_window_s > core_.t_s) return queue(held_, r);
  if (r.t_s > core_.t_s) return queue(pending_, r);
  const int64_t epoch = core_.t_s - r.t_s > config_.history_s ? -1 : replayable_epoch(r.t_s);
  if (epoch < 0) {
    count_too_late(r.t_s);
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

FusionOutcome Eskf::queue(MeasurementLog& q, MeasurementRecord& r) {
  if (q.full()) {
    ++counters_.queue_overflow;
    return FusionOutcome::kRejectedInvalid;
  }
  r.epoch = std::numeric_limits<int64_t>::max();  // sorted by time among the queued
  r.queued = true;
  q.insert(r);
  return FusionOutcome::kQueued;
}

int64_t Eskf::replayable_epoch(double t_s) const {
  const int64_t epoch = imu_.floor_epoch(t_s);
  int64_t cp_epoch = -1;
  if (epoch < 0 || !checkpoints_.at_or_before(epoch, &cp_epoch) || !imu_.contains(cp_epoch)) return -1;
  return epoch;
}

void Eskf::count_too_late(double t_s) {
  ++counters_.too_late;
  emit(t_s, EventType::kMeasurementTooLate, AidKind::kCount, core_.t_s - t_s);
}

void Eskf::record_queued_outcome(uint64_t seq, FusionOutcome outcome) {
  if (!queued_outcomes_.push({seq, outcome})) ++counters_.queued_outcomes_dropped;  // nobody took the oldest
}

size_t Eskf::take_queued_outcomes(std::vector<QueuedOutcome>& out) { return queued_outcomes_.take(out); }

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

bool Eskf::waits_for_rate(const MeasurementRecord& r) const {
  if (!(config_.camera_time.rate_window_s > 0.0)) return false;
  switch (r.kind) {
    case RecordKind::kVisualOdometry:
    case RecordKind::kClone:
    case RecordKind::kHeading: return true;
    case RecordKind::kSatellite: return r.lever_m > 0.0;  // a camera fix, not a plain NE position
    default: return false;
  }
}

void Eskf::release_held() {
  // Held records go into the log at their own epochs, and one replay from the earliest fuses them
  // with everything after: the same as if they had arrived this late.
  int64_t from = std::numeric_limits<int64_t>::max();
  while (held_.size() > 0 && held_[0].t_s + config_.camera_time.rate_window_s <= core_.t_s) {
    MeasurementRecord r = held_[0];
    held_.drop_oldest();
    const int64_t epoch = replayable_epoch(r.t_s);
    if (epoch < 0) {
      count_too_late(r.t_s);
      record_queued_outcome(r.seq, FusionOutcome::kRejectedTooLate);
      continue;
    }
    r.epoch = epoch;
    if (log_.full()) log_.drop_oldest();
    log_.insert(r);
    from = std::min(from, epoch);
  }
  if (from != std::numeric_limits<int64_t>::max()) replay_from(from);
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

FusionOutcome Eskf::fuse_satellite(double t_s, const geo::LatLon& position, const Eigen::Matrix2d& cov_ne_m2,
                                   const CameraPointing& pointing) {
  Eigen::Matrix2d r_ne = cov_ne_m2;
  if (!std::isfinite(t_s) || !geo::is_valid(position) || !sanitize_cov2(r_ne, config_.sat.min_sigma_m) ||
      !(pointing.lever_m >= 0.0 && pointing.lever_m < 1e5)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kSatellite;
  r.t_s = t_s;
  r.z << position.lat_deg, position.lon_deg, 1.0;  // z(2) = 1: geodetic, converted at fusion
  r.r = r_ne;
  r.lever_m = pointing.lever_m;
  r.tilt_from_filter = pointing.tilt_from_filter;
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
                            const Eigen::Matrix2d& cov_ne_m2, double heading_offset_rad, double camera_lever1_m) {
  Eigen::Matrix2d r_ne = cov_ne_m2;
  if (!std::isfinite(t0_s) || !std::isfinite(t1_s) || !(t1_s > t0_s) || !d_ne_m.allFinite() ||
      !std::isfinite(heading_offset_rad) || std::abs(heading_offset_rad) > 1.0 ||
      !(camera_lever1_m >= 0.0 && camera_lever1_m < 1e5) || !sanitize_cov2(r_ne, config_.vo.min_sigma_m)) {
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
  for (const MeasurementLog* q : {&pending_, &held_}) {
    for (size_t i = 0; i < q->size() && !have_clone; ++i) {
      have_clone = (*q)[i].kind == RecordKind::kClone && std::abs((*q)[i].t_s - t0_s) <= kCloneTimeToleranceS;
    }
  }
  if (!have_clone) mark_frame(t0_s);
  MeasurementRecord r;
  r.kind = RecordKind::kVisualOdometry;
  r.t_s = t1_s;
  r.t0_s = t0_s;
  r.z << d_ne_m, heading_offset_rad;
  r.r = r_ne;
  r.lever_m = camera_lever1_m;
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

FusionOutcome Eskf::mark_frame(double t_s, double camera_lever_m) {
  if (!std::isfinite(t_s) || !(camera_lever_m >= 0.0 && camera_lever_m < 1e5)) {
    ++counters_.inputs_dropped;
    return FusionOutcome::kRejectedInvalid;
  }
  MeasurementRecord r;
  r.kind = RecordKind::kClone;
  r.t_s = t_s;
  r.lever_m = camera_lever_m;
  return submit(r);
}

void Eskf::set_matching_throttled(bool throttled) {
  throttled_ = throttled;
  publish();
}
}  // namespace orthonav::estimation::eskf
