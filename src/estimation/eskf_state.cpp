#include "estimation/eskf_state.hpp"

#include <cmath>

#include "geo/attitude.hpp"

namespace orthonav::estimation::eskf {

NominalVector to_vector(const NominalState& x) {
  NominalVector v;
  v.segment<3>(nominal::kP.offset) = x.p_ned_m;
  v.segment<3>(nominal::kV.offset) = x.v_ned_mps;
  v(nominal::kQ.offset + 0) = x.q_body_to_ned.w();
  v(nominal::kQ.offset + 1) = x.q_body_to_ned.x();
  v(nominal::kQ.offset + 2) = x.q_body_to_ned.y();
  v(nominal::kQ.offset + 3) = x.q_body_to_ned.z();
  v.segment<3>(nominal::kBa.offset) = x.b_accel_mps2;
  v.segment<3>(nominal::kBg.offset) = x.b_gyro_radps;
  v(nominal::kBy.offset) = x.b_ahrs_yaw_rad;
  v(nominal::kK.offset) = x.k_vo;
  v.segment<2>(nominal::kCt.offset) = x.b_cam_tilt_rad;
  v.segment<2>(nominal::kAt.offset) = x.b_ahrs_tilt_rad;
  v(nominal::kTc.offset) = x.t_cam_s;
  return v;
}

NominalState from_vector(const NominalVector& v) {
  NominalState x;
  x.p_ned_m = v.segment<3>(nominal::kP.offset);
  x.v_ned_mps = v.segment<3>(nominal::kV.offset);
  x.q_body_to_ned = Eigen::Quaterniond(v(nominal::kQ.offset), v(nominal::kQ.offset + 1), v(nominal::kQ.offset + 2),
                                       v(nominal::kQ.offset + 3))
                        .normalized();
  x.b_accel_mps2 = v.segment<3>(nominal::kBa.offset);
  x.b_gyro_radps = v.segment<3>(nominal::kBg.offset);
  x.b_ahrs_yaw_rad = v(nominal::kBy.offset);
  x.k_vo = v(nominal::kK.offset);
  x.b_cam_tilt_rad = v.segment<2>(nominal::kCt.offset);
  x.b_ahrs_tilt_rad = v.segment<2>(nominal::kAt.offset);
  x.t_cam_s = v(nominal::kTc.offset);
  return x;
}

NominalState inject(const NominalState& x, const ErrVector& dx) {
  NominalState y;
  y.p_ned_m = x.p_ned_m + dx.segment<3>(err::kP.offset);
  y.v_ned_mps = x.v_ned_mps + dx.segment<3>(err::kV.offset);
  // Global error: the correction rotates the attitude in the NED frame (left multiplication).
  y.q_body_to_ned = (geo::quat_exp(dx.segment<3>(err::kTheta.offset)) * x.q_body_to_ned).normalized();
  y.b_accel_mps2 = x.b_accel_mps2 + dx.segment<3>(err::kBa.offset);
  y.b_gyro_radps = x.b_gyro_radps + dx.segment<3>(err::kBg.offset);
  y.b_ahrs_yaw_rad = x.b_ahrs_yaw_rad + dx(err::kBy.offset);
  y.k_vo = x.k_vo + dx(err::kK.offset);
  y.b_cam_tilt_rad = x.b_cam_tilt_rad + dx.segment<2>(err::kCt.offset);
  y.b_ahrs_tilt_rad = x.b_ahrs_tilt_rad + dx.segment<2>(err::kAt.offset);
  y.t_cam_s = x.t_cam_s + dx(err::kTc.offset);
  return y;
}

ErrVector difference(const NominalState& a, const NominalState& b) {
  ErrVector d;
  d.segment<3>(err::kP.offset) = a.p_ned_m - b.p_ned_m;
  d.segment<3>(err::kV.offset) = a.v_ned_mps - b.v_ned_mps;
  d.segment<3>(err::kTheta.offset) = geo::quat_log(a.q_body_to_ned * b.q_body_to_ned.conjugate());
  d.segment<3>(err::kBa.offset) = a.b_accel_mps2 - b.b_accel_mps2;
  d.segment<3>(err::kBg.offset) = a.b_gyro_radps - b.b_gyro_radps;
  d(err::kBy.offset) = a.b_ahrs_yaw_rad - b.b_ahrs_yaw_rad;
  d(err::kK.offset) = a.k_vo - b.k_vo;
  d.segment<2>(err::kCt.offset) = a.b_cam_tilt_rad - b.b_cam_tilt_rad;
  d.segment<2>(err::kAt.offset) = a.b_ahrs_tilt_rad - b.b_ahrs_tilt_rad;
  d(err::kTc.offset) = a.t_cam_s - b.t_cam_s;
  return d;
}

Eigen::Matrix3d skew(const Vector3d& a) {
  Eigen::Matrix3d s;
  s << 0.0, -a.z(), a.y(), a.z(), 0.0, -a.x(), -a.y(), a.x(), 0.0;
  return s;
}

Eigen::Matrix3d so3_left_jacobian(const Vector3d& phi) {
  const double angle = phi.norm();
  const Eigen::Matrix3d k = skew(phi);
  if (angle < 1e-6) {
    // Series: I + K/2 + K^2/6 (error O(angle^3), far below double precision of the result here).
    return Eigen::Matrix3d::Identity() + 0.5 * k + (1.0 / 6.0) * k * k;
  }
  const double a2 = angle * angle;
  return Eigen::Matrix3d::Identity() + (1.0 - std::cos(angle)) / a2 * k + (angle - std::sin(angle)) / (a2 * angle) * k * k;
}

}  // namespace orthonav::estimation::eskf
