#include "estimation/eskf_measurements.hpp"

#include <cmath>

namespace orthonav::estimation::eskf {

Eigen::Matrix3d euler_to_global_rotation(const geo::EulerRad& e) {
  // R = Rz(yaw) Ry(pitch) Rx(roll): dR = [w]x R with w = Rz Ry e_x droll + Rz e_y dpitch + e_z dyaw.
  const Eigen::Matrix3d rz = Eigen::AngleAxisd(e.yaw, Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Matrix3d ry = Eigen::AngleAxisd(e.pitch, Vector3d::UnitY()).toRotationMatrix();
  Eigen::Matrix3d m;
  m.col(0) = rz * ry * Vector3d::UnitX();
  m.col(1) = rz * Vector3d::UnitY();
  m.col(2) = Vector3d::UnitZ();
  return m;
}

Vector3d attitude_h(const NominalState& x) {
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  return {e.roll + x.b_ahrs_tilt_rad.x(), e.pitch + x.b_ahrs_tilt_rad.y(), geo::wrap_pi(e.yaw + x.b_ahrs_yaw_rad)};
}

Linearized<3> attitude_model(const NominalState& x, const geo::EulerRad& z, const Vector3d& sigma_rpy_rad,
                             double max_pitch_rad) {
  Linearized<3> out;
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  if (std::abs(e.pitch) > max_pitch_rad || std::abs(z.pitch) > max_pitch_rad) return out;
  out.y << geo::wrap_pi(z.roll - e.roll - x.b_ahrs_tilt_rad.x()), geo::wrap_pi(z.pitch - e.pitch - x.b_ahrs_tilt_rad.y()),
      geo::wrap_pi(z.yaw - e.yaw - x.b_ahrs_yaw_rad);
  // d(euler) = E^-1 dtheta; det(E) = cos(pitch), bounded away from zero by the check above.
  out.h.block<3, 3>(0, err::kTheta.offset) = euler_to_global_rotation(e).inverse();
  out.h(0, err::kAt.offset) = 1.0;
  out.h(1, err::kAt.offset + 1) = 1.0;
  out.h(2, err::kBy.offset) = 1.0;
  out.r = sigma_rpy_rad.cwiseAbs2().asDiagonal();
  out.ok = true;
  return out;
}

double heading_h(const NominalState& x) { return geo::euler_from_quat(x.q_body_to_ned).yaw; }

Eigen::Matrix2d nadir_fit_gain(const Vector2d& seen_offset_ne_m, double lever_m) {
  if (!(lever_m > 0.0)) return Eigen::Matrix2d::Identity();
  const double n = seen_offset_ne_m.x(), e = seen_offset_ne_m.y();
  Eigen::Matrix2d reflect;
  reflect << n * n - e * e, 2.0 * n * e, 2.0 * n * e, e * e - n * n;
  return Eigen::Matrix2d::Identity() - reflect / (2.0 * lever_m * lever_m);
}

Eigen::Matrix2d nadir_fit_gain(const NominalState& x, double lever_m) {
  const Vector3d ray = x.q_body_to_ned * Vector3d::UnitZ();
  if (!(ray.z() > 0.1) || !(lever_m > 0.0)) return Eigen::Matrix2d::Identity();
  return nadir_fit_gain(lever_m * ray.head<2>() / ray.z(), lever_m);
}

Vector2d camera_pointing_rate_ne(const NominalState& x, const Vector3d& rate_body_radps, double lever_m) {
  const Eigen::Matrix3d r =
      (x.q_body_to_ned * geo::quat_exp(0.5 * x.t_cam_s * rate_body_radps)).normalized().toRotationMatrix();
  const Vector3d ray = r.col(2);
  if (!(ray.z() > 0.1) || !(lever_m > 0.0)) return Vector2d::Zero();  // looking at the horizon: no ground
  const Vector3d rate_ned = r * rate_body_radps;
  // The level nadir shift per unit of horizontal rotation, L (w_e, -w_n), through the fit's gain.
  const Vector2d level = lever_m * Vector2d(rate_ned.y(), -rate_ned.x());
  return nadir_fit_gain(lever_m * ray.head<2>() / ray.z(), lever_m) * level;
}

double yaw_rate_radps(const NominalState& x, const Vector3d& rate_body_radps) {
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  const double c = std::cos(e.pitch);
  if (!(std::abs(c) > 1e-3)) return 0.0;
  return (rate_body_radps.y() * std::sin(e.roll) + rate_body_radps.z() * std::cos(e.roll)) / c;
}

Eigen::RowVector2d camera_tilt_yaw_row(const NominalState& x) {
  const Eigen::Matrix3d r = x.q_body_to_ned.toRotationMatrix();
  if (!(r(2, 2) > 0.1)) return Eigen::RowVector2d::Zero();  // looking at the horizon: no ground
  // Per unit of b_x and b_y: the turn about the vertical, less the perspective's, s x f / 2, with the line
  // of sight's offset s = r_ne / r_d and the level shift f = [0 1; -1 0] (R b)_ne (per unit of height).
  const Vector2d s = r.col(2).head<2>() / r(2, 2);
  Eigen::RowVector2d row;
  for (int i = 0; i < 2; ++i) {
    const Vector3d e = r.col(i);
    const Vector2d f(e.y(), -e.x());
    row(i) = e.z() - 0.5 * (s.x() * f.y() - s.y() * f.x());
  }
  return row;
}

double camera_tilt_yaw_rad(const NominalState& x) { return camera_tilt_yaw_row(x) * x.b_cam_tilt_rad; }

Linearized<1> heading_model(const NominalState& x, double z_yaw_rad, double sigma_rad, double yaw_rate_radps,
                            double max_pitch_rad) {
  Linearized<1> out;
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  if (std::abs(e.pitch) > max_pitch_rad) return out;
  const Eigen::RowVector2d tilt_row = camera_tilt_yaw_row(x);  // held (its attitude dependence is second order)
  out.y(0) = geo::wrap_pi(z_yaw_rad - e.yaw - x.t_cam_s * yaw_rate_radps - tilt_row * x.b_cam_tilt_rad);
  out.h.block<1, 3>(0, err::kTheta.offset) = euler_to_global_rotation(e).inverse().row(2);
  out.h(0, err::kTc.offset) = yaw_rate_radps;
  out.h.block<1, 2>(0, err::kCt.offset) = tilt_row;
  out.r(0, 0) = sigma_rad * sigma_rad;
  out.ok = true;
  return out;
}

double altitude_h(const NominalState& x, double alt_origin_m) {
  const double d2 = x.p_ned_m.x() * x.p_ned_m.x() + x.p_ned_m.y() * x.p_ned_m.y();
  return alt_origin_m - x.p_ned_m.z() + d2 / (2.0 * kEarthRadiusM);
}

Linearized<1> altitude_model(const NominalState& x, double z_alt_m, double alt_origin_m, double sigma_m) {
  Linearized<1> out;
  out.y(0) = z_alt_m - altitude_h(x, alt_origin_m);
  out.h(0, err::kP.offset + 0) = x.p_ned_m.x() / kEarthRadiusM;
  out.h(0, err::kP.offset + 1) = x.p_ned_m.y() / kEarthRadiusM;
  out.h(0, err::kP.offset + 2) = -1.0;
  out.r(0, 0) = sigma_m * sigma_m;
  out.ok = true;
  return out;
}

Vector2d position_ne_h(const NominalState& x, double tau_s) {
  return x.p_ned_m.head<2>() + tau_s * x.v_ned_mps.head<2>();
}

namespace {

Eigen::Matrix2d rot_ne(double a) {
  Eigen::Matrix2d r;
  r << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
  return r;
}

// Where a camera turned by a small rotation a (its x, y components) looks on the ground, per unit of
// height: (a x e_z) restricted to the horizontal = (a_y, -a_x). In body axes for the camera tilt, in
// NED for the filter's attitude error.
const Eigen::Matrix2d kNadirShift{{0.0, 1.0}, {-1.0, 0.0}};

// d Rz / d yaw = Rz rot90.
const Eigen::Matrix2d kRot90{{0.0, -1.0}, {1.0, 0.0}};

// The level nadir shift of a body tilt b, before the fit's gain: L kNadirShift (R (b_x, b_y, 0))_ne
// (camera_tilt_shift_ne; Rz(yaw) kNadirShift L when level).
Eigen::Matrix2d camera_tilt_jacobian(const Eigen::Matrix3d& r, double camera_lever_m) {
  return camera_lever_m * kNadirShift * r.topLeftCorner<2, 2>();
}

// d/d dtheta of the tilt's level shift, L kNadirShift (Exp(dtheta) R b)_ne = -L kNadirShift [R b x]_ne.
Eigen::Matrix<double, 2, 3> camera_tilt_attitude_jacobian(const Eigen::Matrix3d& r, double camera_lever_m,
                                                          const Vector2d& b) {
  const Vector3d rb = r * Vector3d(b.x(), b.y(), 0.0);
  Eigen::Matrix3d skew;
  skew << 0.0, -rb.z(), rb.y(), rb.z(), 0.0, -rb.x(), -rb.y(), rb.x(), 0.0;
  return -camera_lever_m * kNadirShift * skew.topRows<2>();
}

// The VO tilt term's G1 - G0: G1 at the current attitude through nadir_gain1, G0 the clone's turned to
// the current yaw less the turn since, through nadir_gain0 (zero when either end has no lever).
Eigen::Matrix2d vo_tilt_jacobian(const NominalState& x, const CloneSlot& clone, const VoCameraGeometry& camera) {
  if (!(camera.lever1_m > 0.0) || !(clone.camera_lever_m > 0.0)) return Eigen::Matrix2d::Zero();
  return camera.nadir_gain1 * camera_tilt_jacobian(x.q_body_to_ned.toRotationMatrix(), camera.lever1_m) -
         camera.nadir_gain0 * rot_ne(heading_h(x) - camera.turn_rad) * clone.tilt_jacobian_body;
}

// The VO time-offset term's v + c1 - g0: how much faster the seen ground moves at t1 than at t0.
Vector2d vo_seen_rate_change(const NominalState& x, const CloneSlot& clone, const VoCameraGeometry& camera) {
  return x.v_ned_mps.head<2>() + camera.pointing_rate1_ne_mps - clone.seen_ground_rate_ne_mps;
}

// VO's D -> M D: both frames were placed with yaws t_cam psi' behind, and with the tilt's yaw part behind
// (with the tilt term), which turns the pair's coordinates by as much (eskf_measurements.hpp).
Eigen::Matrix2d vo_late_yaw(const NominalState& x, const VoCameraGeometry& camera, bool tilt) {
  return Eigen::Matrix2d::Identity() -
         (x.t_cam_s * camera.yaw_rate1_radps + (tilt ? double(camera.tilt_yaw_row1 * x.b_cam_tilt_rad) : 0.0)) * kRot90;
}

bool vo_has_tilt(const CloneSlot& clone, const VoCameraGeometry& camera) {
  return camera.lever1_m > 0.0 && clone.camera_lever_m > 0.0;
}

}  // namespace

Vector2d camera_tilt_shift_ne(const NominalState& x, double camera_lever_m, const Eigen::Matrix2d& gain) {
  return gain * camera_tilt_jacobian(x.q_body_to_ned.toRotationMatrix(), camera_lever_m) * x.b_cam_tilt_rad;
}

Eigen::Matrix2d vo_clone_nadir_gain(const NominalState& x, double lever1_m, double lever0_m, const Vector2d& d_ne_m) {
  const Vector3d ray = x.q_body_to_ned * Vector3d::UnitZ();
  if (!(ray.z() > 0.1) || !(lever1_m > 0.0)) return nadir_fit_gain(d_ne_m, lever0_m);
  return nadir_fit_gain(lever1_m * ray.head<2>() / ray.z() + d_ne_m, lever0_m);
}

Eigen::Matrix2d vo_clone_tilt_jacobian(const NominalState& x, double camera_lever_m) {
  if (!(camera_lever_m > 0.0)) return Eigen::Matrix2d::Zero();
  return rot_ne(-heading_h(x)) * camera_tilt_jacobian(x.q_body_to_ned.toRotationMatrix(), camera_lever_m);
}

Vector2d camera_tilt_shift_ne(const NominalState& x, double camera_lever_m) {
  return camera_tilt_shift_ne(x, camera_lever_m, nadir_fit_gain(x, camera_lever_m));
}

Linearized<2> position_ne_model(const NominalState& x, const Vector2d& z_ne_m, const Eigen::Matrix2d& r_ne_m2,
                                double tau_s, const CameraPointing& pointing, const Vector2d& pointing_rate_ne_mps) {
  Linearized<2> out;
  out.y = z_ne_m - position_ne_h(x, tau_s);
  out.h.block<2, 2>(0, err::kP.offset) = Eigen::Matrix2d::Identity();
  out.h.block<2, 2>(0, err::kV.offset) = tau_s * Eigen::Matrix2d::Identity();
  const double lever = pointing.lever_m;
  if (lever > 0.0) {
    const Vector2d seen_rate = x.v_ned_mps.head<2>() + pointing_rate_ne_mps;
    out.y -= x.t_cam_s * seen_rate;
    out.h.block<2, 2>(0, err::kV.offset) += x.t_cam_s * Eigen::Matrix2d::Identity();
    out.h.block<2, 1>(0, err::kTc.offset) = seen_rate;
    const Eigen::Matrix3d rot = x.q_body_to_ned.toRotationMatrix();
    const Eigen::Matrix2d gain = nadir_fit_gain(x, lever);
    const Eigen::Matrix2d hb = gain * camera_tilt_jacobian(rot, lever);
    out.y -= hb * x.b_cam_tilt_rad;
    out.h.block<2, 2>(0, err::kCt.offset) = hb;
    // The tilt's axes turn with the attitude (W held).
    out.h.block<2, 3>(0, err::kTheta.offset) = gain * camera_tilt_attitude_jacobian(rot, lever, x.b_cam_tilt_rad);
    if (pointing.tilt_from_filter) out.h.block<2, 2>(0, err::kTheta.offset) += gain * lever * kNadirShift;
  }
  out.r = r_ne_m2;
  out.ok = true;
  return out;
}

Vector2d vo_displacement_h(const NominalState& x, const Clones& clones, int slot, double tau1_s,
                           double heading_offset_used_rad, const VoCameraGeometry& camera) {
  const double a = x.b_ahrs_yaw_rad - heading_offset_used_rad;
  const CloneSlot& clone = clones[slot];
  const Vector2d d = position_ne_h(x, tau1_s) - clone.p_ne_m;
  const Vector2d seen = vo_late_yaw(x, camera, vo_has_tilt(clone, camera)) * d +
                        vo_tilt_jacobian(x, clone, camera) * x.b_cam_tilt_rad +
                        x.t_cam_s * vo_seen_rate_change(x, clone, camera);
  return x.k_vo * rot_ne(a) * seen;
}

Linearized<2> vo_displacement_model(const NominalState& x, const Clones& clones, int slot, const Vector2d& z_ne_m,
                                    const Eigen::Matrix2d& r_ne_m2, double tau1_s, double heading_offset_used_rad,
                                    const VoCameraGeometry& camera) {
  Linearized<2> out;
  if (slot < 0 || slot >= kMaxClones || !clones[slot].active) return out;
  out.y = z_ne_m - vo_displacement_h(x, clones, slot, tau1_s, heading_offset_used_rad, camera);
  const double k = x.k_vo, a = x.b_ahrs_yaw_rad - heading_offset_used_rad;
  const Eigen::Matrix2d r = rot_ne(a);
  Eigen::Matrix2d dr;  // d Rz / da
  dr << -std::sin(a), -std::cos(a), std::cos(a), -std::sin(a);
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  const Vector2d d_true = position_ne_h(x, tau1_s) - clones[slot].p_ne_m;
  const Eigen::Matrix2d g = vo_tilt_jacobian(x, clones[slot], camera);
  const Vector2d rate_change = vo_seen_rate_change(x, clones[slot], camera);
  const bool tilt = vo_has_tilt(clones[slot], camera);
  const Eigen::Matrix2d m = vo_late_yaw(x, camera, tilt);
  const Vector2d d = m * d_true + g * x.b_cam_tilt_rad + x.t_cam_s * rate_change;
  out.h.block<2, 2>(0, err::kP.offset) = k * r * m;
  out.h.block<2, 2>(0, err::kV.offset) = k * r * (tau1_s * m + x.t_cam_s * Eigen::Matrix2d::Identity());
  out.h.block<2, 1>(0, err::kTc.offset) = k * r * (rate_change - camera.yaw_rate1_radps * kRot90 * d_true);
  out.h.block<2, 2>(0, clone_slice(slot).offset) = -k * r * m;
  out.h.block<2, 1>(0, err::kBy.offset) = k * dr * d;
  out.h.block<2, 1>(0, err::kK.offset) = r * d;
  if (tilt) {
    const Eigen::Matrix3d rot = x.q_body_to_ned.toRotationMatrix();
    out.h.block<2, 2>(0, err::kCt.offset) = k * r * (g - (kRot90 * d_true) * camera.tilt_yaw_row1);
    // G1's axes turn with the attitude (W1 held), G0's with the yaw (W0 held): d (G0 b) / d yaw = W0 rot90 Rz G0_body b.
    const Vector2d turned0 = rot_ne(heading_h(x) - camera.turn_rad) * clones[slot].tilt_jacobian_body * x.b_cam_tilt_rad;
    out.h.block<2, 3>(0, err::kTheta.offset) =
        k * r *
        (camera.nadir_gain1 * camera_tilt_attitude_jacobian(rot, camera.lever1_m, x.b_cam_tilt_rad) -
         (camera.nadir_gain0 * kRot90 * turned0) * euler_to_global_rotation(e).inverse().row(2));
  }
  out.r = r_ne_m2;
  out.ok = true;
  return out;
}

Eigen::Matrix<double, kCloneDim, kAugSize> clone_jacobian(double tau_s) {
  Eigen::Matrix<double, kCloneDim, kAugSize> j = Eigen::Matrix<double, kCloneDim, kAugSize>::Zero();
  j.block<2, 2>(0, err::kP.offset) = Eigen::Matrix2d::Identity();
  j.block<2, 2>(0, err::kV.offset) = tau_s * Eigen::Matrix2d::Identity();
  return j;
}

}  // namespace orthonav::estimation::eskf
