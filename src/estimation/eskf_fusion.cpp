// Fusion per aid source (the same code on time and in replays): each measurement's model from
// eskf_measurements, its deweighting, the gated Joseph-form update and the aid bookkeeping; the
// attitude's (re-)alignment; VO clones; covariance repair.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "estimation/eskf.hpp"
#include "estimation/eskf_internal.hpp"
#include "estimation/eskf_measurements.hpp"
#include "estimation/eskf_update.hpp"

namespace orthonav::estimation::eskf {

using namespace detail;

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
    case RecordKind::kHeading: o = apply_heading(c, r, first); break;
  }
  r.outcome = o;
  if (first && r.queued) record_queued_outcome(r.seq, o);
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
  if (correction_ne) *correction_ne = u.dx.template segment<2>(err::kP.offset);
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
    d(err::kK.offset) = config_.vo_scale.initial_sigma * config_.vo_scale.initial_sigma;
    d.segment<2>(err::kCt.offset).setConstant(config_.camera_tilt.initial_sigma_rad * config_.camera_tilt.initial_sigma_rad);
    d.segment<2>(err::kAt.offset).setConstant(config_.ahrs_tilt.sigma_rad * config_.ahrs_tilt.sigma_rad);
    d(err::kTc.offset) = config_.camera_time.initial_sigma_s * config_.camera_time.initial_sigma_s;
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

Vector3d Eskf::smoothed_body_rate_radps(const Core& c) {
  return c.has_smoothed_gyro ? Vector3d(c.smoothed_gyro_radps - c.x.b_gyro_radps) : Vector3d::Zero();
}

Vector3d Eskf::camera_body_rate_radps(const Core& c, double t_s) const {
  const double w = config_.camera_time.rate_window_s;
  if (!(w > 0.0)) return smoothed_body_rate_radps(c);
  // The exposure's window [t, t + t_cam] (either sign), widened to the smoothing length round its
  // middle (one sample's noise biases t_cam toward 0, CameraTimeNoise), ending by t + w: the IMU the
  // record waited for, so a replay sees the same samples.
  const double t_cam = std::clamp(c.x.t_cam_s, -w, w);
  const double mid = t_s + 0.5 * t_cam;
  const double half = 0.5 * std::max(std::abs(t_cam), config_.camera_time.rate_smoothing_s);
  Vector3d mean = Vector3d::Zero();
  if (!imu_.mean_gyro(mid - half, std::min(mid + half, t_s + w), &mean)) return smoothed_body_rate_radps(c);
  return mean - c.x.b_gyro_radps;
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
  // (Re-)alignment: the AHRS attitude less its biases b = (b_roll, b_pitch, b_yaw) becomes the
  // nominal attitude, and the attitude error is the AHRS noise less the biases' errors:
  // dtheta = E (n_rpy - db), so its covariance is E (diag(sigma^2) + P_bb) E^T and its
  // correlations with the rest -E P_b,: .
  auto align = [&] {
    geo::EulerRad zt = z;
    zt.roll = z.roll - c.x.b_ahrs_tilt_rad.x();
    zt.pitch = z.pitch - c.x.b_ahrs_tilt_rad.y();
    zt.yaw = geo::wrap_pi(z.yaw - c.x.b_ahrs_yaw_rad);
    shift_clone_yaws(c.clones, geo::wrap_pi(zt.yaw - geo::euler_from_quat(c.x.q_body_to_ned).yaw));
    c.x.q_body_to_ned = geo::quat_from_euler(zt);
    const Eigen::Matrix3d e = euler_to_global_rotation(zt);
    constexpr int T = err::kTheta.offset;
    constexpr std::array<int, 3> kB{err::kAt.offset, err::kAt.offset + 1, err::kBy.offset};
    zero_rows_cols(c.p, T, 3);
    Eigen::Matrix<double, 3, kAugSize> p_b;  // rows of P for (b_roll, b_pitch, b_yaw)
    for (int i = 0; i < 3; ++i) p_b.row(i) = c.p.row(kB[i]);
    Eigen::Matrix3d p_bb;
    for (int i = 0; i < 3; ++i) p_bb.col(i) = p_b.col(kB[i]);
    c.p.middleRows<3>(T) = -e * p_b;
    c.p.middleCols<3>(T) = c.p.middleRows<3>(T).transpose();
    c.p.block<3, 3>(T, T) = e * (Eigen::Matrix3d(sigma.cwiseAbs2().asDiagonal()) + p_bb) * e.transpose();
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

FusionOutcome Eskf::apply_heading(Core& c, const MeasurementRecord& r, bool first) {
  const HeadingAidConfig& a = config_.heading;
  AidSourceStatus& s = c.aid[static_cast<int>(AidKind::kHeading)];
  const Linearized<1> lin =
      heading_model(c.x, r.z(0), std::sqrt(r.r(0, 0)), yaw_rate_radps(c.x, camera_body_rate_radps(c, r.t_s)));
  if (!c.aligned || !lin.ok) {
    aid_on_received(s, r.t_s);
    aid_on_outcome(s, a.aid, r.t_s, FusionOutcome::kRejectedModel);
    return FusionOutcome::kRejectedModel;
  }
  // Heading re-anchor (see HeadingAidConfig): u moves the true yaw by +1 (the global rotation of a
  // unit yaw step, H u = 1) and the AHRS bias by -1, leaving the AHRS's own yaw (yaw + b) where it
  // is — the direction only the matcher observes.
  const double y = lin.y(0), r_used = s.noise_scale * lin.r(0, 0);
  const double nis = y * y / ((lin.h * c.p * lin.h.transpose())(0, 0) + r_used);
  if (!(nis > thresholds(AidKind::kHeading).gate)) {
    c.heading_rejected_t_s = kNever;  // the matcher agrees again: only consecutive rejections count
  } else if (a.aid.gate_enabled) {
    const bool agrees = r.t_s - c.heading_rejected_t_s <= a.reanchor_window_s &&
                        std::abs(y - c.heading_rejected_y_rad) <= 3.0 * std::sqrt(r_used + c.heading_rejected_r_rad2);
    if (!agrees) {
      c.heading_rejected_t_s = r.t_s;
      c.heading_rejected_y_rad = y;
      c.heading_rejected_r_rad2 = r_used;
    } else {
      AugVector u = AugVector::Zero();
      u.segment<3>(err::kTheta.offset) = euler_to_global_rotation(geo::euler_from_quat(c.x.q_body_to_ned)).col(2);
      u(err::kBy.offset) = -1.0;
      c.p += (y * y) * u * u.transpose();
      c.heading_rejected_t_s = kNever;
      if (first) emit(r.t_s, EventType::kHeadingReanchor, AidKind::kHeading, std::abs(y));
    }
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
  const Vector3d rate = camera_body_rate_radps(c, r.t_s);
  const CloneSlot& clone = c.clones[slot];
  const VoCameraGeometry camera{config_.vo_camera_tilt ? r.lever_m : 0.0,
                                geo::wrap_pi(heading_h(c.x) - clone.yaw_rad),
                                camera_pointing_rate_ne(c.x, rate, r.lever_m),
                                yaw_rate_radps(c.x, rate),
                                nadir_fit_gain(c.x, r.lever_m),
                                vo_clone_nadir_gain(c.x, r.lever_m, clone.camera_lever_m,
                                                    position_ne_h(c.x, r.t_s - c.t_s) - clone.p_ne_m),
                                camera_tilt_yaw_row(c.x)};
  const Linearized<2> lin = vo_displacement_model(c.x, c.clones, slot, z, r.r, r.t_s - c.t_s, r.z(2), camera);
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
  c.clones[slot].yaw_rad = heading_h(c.x);
  c.clones[slot].camera_lever_m = r.lever_m;
  c.clones[slot].tilt_jacobian_body = vo_clone_tilt_jacobian(c.x, r.lever_m);
  c.clones[slot].seen_ground_rate_ne_mps =
      c.x.v_ned_mps.head<2>() + camera_pointing_rate_ne(c.x, camera_body_rate_radps(c, r.t_s), r.lever_m);
}

FusionOutcome Eskf::apply_position(Core& c, const MeasurementRecord& r, AidKind kind, bool first) {
  const bool geodetic = r.z(2) != 0.0;
  const Eigen::Vector2d z = geodetic ? to_ne(c, r.z(0), r.z(1)) : Eigen::Vector2d(r.z.head<2>());
  const double tau = r.t_s - c.t_s;
  const double lever_m = kind == AidKind::kSatellite ? r.lever_m : 0.0;
  const Vector2d pointing_rate = camera_pointing_rate_ne(c.x, camera_body_rate_radps(c, r.t_s), lever_m);
  Linearized<2> lin = position_ne_model(c.x, z, r.r, tau, {lever_m, r.tilt_from_filter}, pointing_rate);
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
  // A re-anchor puts the aircraft where the fix says, less the camera tilt's and time offset's shifts.
  const Vector2d camera_shift =
      lever_m > 0.0 ? Vector2d(camera_tilt_shift_ne(c.x, lever_m) +
                               c.x.t_cam_s * (c.x.v_ned_mps.head<2>() + pointing_rate))
                    : Vector2d::Zero();
  return on_position_rejected(c, r, kind, z - camera_shift, lin.y, tau, first);
}

}  // namespace orthonav::estimation::eskf
