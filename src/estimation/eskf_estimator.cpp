#include "estimation/eskf_estimator.hpp"

namespace orthonav::estimation {

EskfEstimator::EskfEstimator(eskf::EskfConfig config) : filter_(config) {}

void EskfEstimator::initialize(const InitialFix& fix) { filter_.initialize(fix); }

void EskfEstimator::on_imu(const ImuInput& imu) { filter_.on_imu(imu.t_s, imu.gyro_radps, imu.accel_mps2); }

void EskfEstimator::on_attitude(const AttitudeInput& att) {
  filter_.fuse_attitude(att.t_s, {att.roll_rad, att.pitch_rad, att.yaw_rad});
}

void EskfEstimator::on_altitude(const AltitudeInput& alt) { filter_.fuse_altitude(alt.t_s, alt.alt_m); }

void EskfEstimator::on_camera_frame(double t_s) { filter_.mark_frame(t_s); }

void EskfEstimator::on_camera_frame(double t_s, double camera_height_m) { filter_.mark_frame(t_s, camera_height_m); }

NavEstimate EskfEstimator::estimate_at(double t_s) const {
  const eskf::GpsOutputSnapshot g = gps_output(t_s);
  NavEstimate e;
  e.t_s = t_s;
  e.valid = g.valid;
  e.position = g.position;
  e.v_ned_mps = g.v_ned_mps;
  e.horiz_sigma_m = g.horiz_accuracy_m;
  e.source = g.source;
  return e;
}

eskf::FusionOutcome EskfEstimator::on_vo(const VoDisplacement& vo) {
  return filter_.fuse_vo(vo.t0_s, vo.t1_s, vo.d_ne_m, vo.cov_ne_m2, vo.heading_offset_rad, vo.camera_height_m);
}

eskf::FusionOutcome EskfEstimator::on_sat_fix(const SatFix& fix) {
  return filter_.fuse_satellite(fix.t_s, fix.position, fix.cov_ne_m2, {fix.camera_height_m, fix.tilt_from_filter});
}

eskf::FusionOutcome EskfEstimator::on_hint(const OperatorHint& hint) {
  return filter_.fuse_hint(hint.t_s, hint.position, hint.sigma_h_m);
}

eskf::FusionOutcome EskfEstimator::on_heading(const HeadingMeasurement& heading) {
  return filter_.fuse_heading(heading.t_s, heading.yaw_rad, heading.sigma_rad);
}

}  // namespace orthonav::estimation
