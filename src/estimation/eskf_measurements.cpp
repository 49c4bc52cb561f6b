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

Vector2d camera_pointing_rate_ne(const NominalState& x, const Vector3d& rate_body_radps, double lever_m) {
  // At the middle of [t, t + t_cam]: the mean rate over the offset, to second order.
  const Eigen::Matrix3d r =
      (x.q_body_to_ned * geo::quat_exp(0.5 * x.t_cam_s * rate_body_radps)).normalized().toRotationMatrix();
  const Vector3d ray = r.col(2);
  const Vector3d ray_rate = r * Vector3d(rate_body_radps.y(), -rate_body_radps.x(), 0.0);  // R (w x e_z)
  if (!(ray.z() > 0.1) || !(lever_m > 0.0)) return Vector2d::Zero();  // looking at the horizon: no ground
  return lever_m * (ray_rate.head<2>() / ray.z() - ray.head<2>() * ray_rate.z() / (ray.z() * ray.z()));
}

double yaw_rate_radps(const NominalState& x, const Vector3d& rate_body_radps) {
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  const double c = std::cos(e.pitch);
  if (!(std::abs(c) > 1e-3)) return 0.0;
  return (rate_body_radps.y() * std::sin(e.roll) + rate_body_radps.z() * std::cos(e.roll)) / c;
}

Linearized<1> heading_model(const NominalState& x, double z_yaw_rad, double sigma_rad, double yaw_rate_radps,
                            double max_pitch_rad) {
  Linearized<1> out;
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  if (std::abs(e.pitch) > max_pitch_rad) return out;
  out.y(0) = geo::wrap_pi(z_yaw_rad - e.yaw - x.t_cam_s * yaw_rate_radps);
  out.h.block<1, 3>(0, err::kTheta.offset) = euler_to_global_rotation(e).inverse().row(2);
  out.h(0, err::kTc.offset) = yaw_rate_radps;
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

// d s / d b (camera_tilt_shift_ne): L Rz(yaw) kNadirShift.
Eigen::Matrix2d camera_tilt_jacobian(double yaw_rad, double camera_lever_m) {
  return camera_lever_m * rot_ne(yaw_rad) * kNadirShift;
}

// The VO tilt term's G1 - G0 at the current yaw (zero when either end has no lever).
Eigen::Matrix2d vo_tilt_jacobian(double yaw_rad, const CloneSlot& clone, const VoCameraGeometry& camera) {
  if (!(camera.lever1_m > 0.0) || !(clone.camera_lever_m > 0.0)) return Eigen::Matrix2d::Zero();
  return camera_tilt_jacobian(yaw_rad, camera.lever1_m) -
         camera_tilt_jacobian(yaw_rad - camera.turn_rad, clone.camera_lever_m);
}

// The VO time-offset term's v + c1 - g0: how much faster the seen ground moves at t1 than at t0.
Vector2d vo_seen_rate_change(const NominalState& x, const CloneSlot& clone, const VoCameraGeometry& camera) {
  return x.v_ned_mps.head<2>() + camera.pointing_rate1_ne_mps - clone.seen_ground_rate_ne_mps;
}

}  // namespace

Vector2d camera_tilt_shift_ne(const NominalState& x, double camera_lever_m) {
  return camera_tilt_jacobian(heading_h(x), camera_lever_m) * x.b_cam_tilt_rad;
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
    const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
    const Eigen::Matrix2d hb = camera_tilt_jacobian(e.yaw, lever);
    const Vector2d shift = hb * x.b_cam_tilt_rad;
    out.y -= shift;
    out.h.block<2, 2>(0, err::kCt.offset) = hb;
    // The shift turns with the yaw: d s / d dtheta = (d Rz / d yaw) M b L  (d yaw / d dtheta), the
    // latter the heading model's row.
    out.h.block<2, 3>(0, err::kTheta.offset) = (kRot90 * shift) * euler_to_global_rotation(e).inverse().row(2);
    if (pointing.tilt_from_filter) out.h.block<2, 2>(0, err::kTheta.offset) += lever * kNadirShift;
  }
  out.r = r_ne_m2;
  out.ok = true;
  return out;
}

Vector2d vo_displacement_h(const NominalState& x, const Clones& clones, int slot, double tau1_s,
                           double heading_offset_used_rad, const VoCameraGeometry& camera) {
  const double a = x.b_ahrs_yaw_rad - heading_offset_used_rad;
  const CloneSlot& clone = clones[slot];
  const Vector2d seen = position_ne_h(x, tau1_s) - clone.p_ne_m +
                        vo_tilt_jacobian(heading_h(x), clone, camera) * x.b_cam_tilt_rad +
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
  const Eigen::Matrix2d g = vo_tilt_jacobian(e.yaw, clones[slot], camera);
  const Vector2d rate_change = vo_seen_rate_change(x, clones[slot], camera);
  const Vector2d d = position_ne_h(x, tau1_s) - clones[slot].p_ne_m + g * x.b_cam_tilt_rad + x.t_cam_s * rate_change;
  out.h.block<2, 2>(0, err::kP.offset) = k * r;
  out.h.block<2, 2>(0, err::kV.offset) = k * (tau1_s + x.t_cam_s) * r;
  out.h.block<2, 1>(0, err::kTc.offset) = k * r * rate_change;
  out.h.block<2, 2>(0, clone_slice(slot).offset) = -k * r;
  out.h.block<2, 1>(0, err::kBy.offset) = k * dr * d;
  out.h.block<2, 1>(0, err::kK.offset) = r * d;
  if (!g.isZero()) {
    out.h.block<2, 2>(0, err::kCt.offset) = k * r * g;
    // Both G turn with the yaw: d (G b) / d yaw = rot90 G b (Rz' = rot90 Rz, and rot90 commutes with Rz).
    out.h.block<2, 3>(0, err::kTheta.offset) =
        k * r * (kRot90 * g * x.b_cam_tilt_rad) * euler_to_global_rotation(e).inverse().row(2);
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
