// ESKF measurement models, pure maths: for each aid, the predicted observation h(x), the
// innovation y = z - h(x) and the Jacobian H = dh/d(dx) over the augmented error state (15 +
// clones, global attitude error), plus the nominal noise R. No bookkeeping, no gating here.
//
// Time alignment: a measurement at t_m is fused at the IMU epoch t_e <= t_m just before it;
// models that observe position take tau = t_m - t_e and predict p(t_m) ~= p + tau v. A camera frame
// stamped t_m was exposed t_cam later (the time-offset state): see camera_pointing_rate_ne.
#pragma once

#include "estimation/eskf_state.hpp"
#include "geo/attitude.hpp"

namespace orthonav::estimation::eskf {

template <int M>
struct Linearized {
  bool ok = false;  // false: the model cannot be evaluated here (e.g. gimbal lock); drop the measurement
  Eigen::Matrix<double, M, 1> y = Eigen::Matrix<double, M, 1>::Zero();  // innovation z - h(x)
  Eigen::Matrix<double, M, kAugSize> h = Eigen::Matrix<double, M, kAugSize>::Zero();
  Eigen::Matrix<double, M, M> r = Eigen::Matrix<double, M, M>::Zero();  // nominal noise covariance
};

// Mean Earth radius used for the tangent-plane curvature of altitude, m.
inline constexpr double kEarthRadiusM = 6371000.0;

// --- Autopilot attitude (ATTITUDE, 3-2-1 Euler) ---
// z = (roll, pitch, yaw); h = euler(q) + (b_roll, b_pitch, b_yaw): the AHRS reports the true
// attitude plus its slow tilt error and its heading bias. H_theta = E^-1 with
// E = [Rz Ry e_x, Rz e_y, e_z] mapping Euler-angle perturbations to a global rotation;
// H_roll,b_roll = H_pitch,b_pitch = H_yaw,b_yaw = 1. Innovations are wrapped to (-pi, pi].
// Not evaluated within max_pitch_rad of +-90 deg (3-2-1 gimbal lock; never in fixed-wing flight).
Vector3d attitude_h(const NominalState& x);
Linearized<3> attitude_model(const NominalState& x, const geo::EulerRad& z, const Vector3d& sigma_rpy_rad,
                             double max_pitch_rad = 1.4);

// --- The camera time offset t_cam: what a frame shows is t_cam after its stamp ---
// The matcher and VO place a frame stamped t with the attitude at t, but it was exposed at t + t_cam.
// So it shows the ground where the camera looked then: the aircraft t_cam v further on, and its line of
// sight t_cam further through its rotation. The line of sight r = R e_z (nadir camera, NED) meets the
// ground L below at L (r_n, r_e) / r_d off the aircraft; with dr/dt = R (w x e_z), w the body rate,
// that point moves at
//   c = L (dr_ne / r_d - r_ne dr_d / r_d^2)                (camera_pointing_rate_ne)
// taken at the middle of [t, t + t_cam] (R Exp(w t_cam / 2), the body rate held), so t_cam c is the
// swing's shift to second order, from the gyro averaged over CameraTimeNoise::rate_smoothing_s.
// Known flaw (docs/estimation.md, session 16): VO and the matcher measure the nadir, about which a yaw
// turns the footprint, so only c's roll/pitch part moves what they see; this model keeps all of c.
// In a coordinated turn at bank phi and yaw rate psi' it is L tan(phi) psi' forward: 100 m/s at 30 deg,
// 800 m and 30 m/s, three times the aircraft's own speed, so a 50 ms offset puts a fix 6.5 m ahead.
// A fix then sees p + t_cam (v + c) (H_t = v + c, H_v += t_cam; c is held at the nominal: its own
// dependence on the state is second order), and the matcher's heading yaw + t_cam psi'.
// Straight and level, c = 0 and t_cam v is along the track like a pitch tilt L b_y: the turns, where
// c is large and the tilt's shift is not, tell them apart.
Vector2d camera_pointing_rate_ne(const NominalState& x, const Vector3d& rate_body_radps, double lever_m);
// The yaw rate of the 3-2-1 Euler angles: psi' = (w_y sin(roll) + w_z cos(roll)) / cos(pitch).
double yaw_rate_radps(const NominalState& x, const Vector3d& rate_body_radps);

// --- True heading (the satellite matcher's rotation between the orthorectified frame and the map) ---
// z = yaw at the frame's exposure; h = euler(q).yaw + t_cam psi', H_theta = row 3 of E^-1, H_t = psi'
// (yaw_rate_radps, held). Not biased by the AHRS: with the attitude aid's z_yaw - h_yaw = b_yaw this
// is what makes the heading bias observable.
double heading_h(const NominalState& x);
Linearized<1> heading_model(const NominalState& x, double z_yaw_rad, double sigma_rad, double yaw_rate_radps = 0.0,
                            double max_pitch_rad = 1.4);

// --- Barometric / autopilot altitude (same reference as the start-up fix) ---
// h = alt0 - p_d + (p_n^2 + p_e^2) / (2 R_e): the tangent plane rises above the ellipsoid away
// from the origin (2 m at 5 km), so a constant altitude is not a constant NED down.
double altitude_h(const NominalState& x, double alt_origin_m);
Linearized<1> altitude_model(const NominalState& x, double z_alt_m, double alt_origin_m, double sigma_m);

// --- Absolute horizontal position (satellite match, operator hint, start-up fix) ---
// How the camera pointed when a satellite fix was taken: its height above the ground it matched (the
// lever that turns a pointing error into a position error; 0: the fix observes none, e.g. a position
// from elsewhere) and whether the frame was placed with the filter's own roll/pitch (then the
// filter's tilt error moves the fix too; otherwise the autopilot's sample did, noise of the fix's).
struct CameraPointing {
  double lever_m = 0.0;
  bool tilt_from_filter = false;
};

// z = p_ne(t_m) in the local frame; h = p_ne + tau v_ne (+ for a satellite fix, L > 0: the camera
// tilt's shift and t_cam (v_ne + c), c = pointing_rate_ne_mps, camera_pointing_rate_ne at the fix).
// A frame placed with the filter's tilt, whose true attitude is Exp(dtheta) R, looks along
// e_z + dtheta x e_z: the fix moves by L (dtheta_e, -dtheta_n) (global error, NED; small angles),
// H_theta[0:2] = L [0 1; -1 0]. The nominal shift is zero (dtheta's mean is zero).
Vector2d position_ne_h(const NominalState& x, double tau_s);
Linearized<2> position_ne_model(const NominalState& x, const Vector2d& z_ne_m, const Eigen::Matrix2d& r_ne_m2,
                                double tau_s, const CameraPointing& pointing = {},
                                const Vector2d& pointing_rate_ne_mps = Vector2d::Zero());

// --- The camera tilt's shift of a satellite fix ---
// The matcher places the frame with the filter's attitude and the nominal mount. A camera tilted
// further by b = (about body x, about body y) looks along e_z + b x e_z, i.e. (b_y, -b_x) off nadir
// in body (forward, right), so the fix lands, at lever L (the camera's height above the ground):
//   s = L Rz(yaw) (b_y, -b_x)  on (north, east)   (small angles; the aircraft's own roll and pitch
//                                                  change it at second order only)
//   H_b = L Rz(yaw) [0 1; -1 0]. Its direction turns with the heading while a map offset does not:
// fixes at different headings separate the two.
Vector2d camera_tilt_shift_ne(const NominalState& x, double camera_lever_m);

// --- Visual odometry: ground-plane displacement over [t0, t1] ---
// VO measures the displacement in the camera's heading frame, scaled by k (its focal and height
// errors), and the caller rotates it into NED with the AHRS yaw minus the heading bias b_used it
// corrected. The AHRS yaw is the true yaw plus b, so the rotation it used is off by a = b - b_used:
//   z = k Rz(a) (p_ne(t1) - p_ne(t0)),  Rz(a) = [cos a, -sin a; sin a, cos a] on (north, east);
//   h = k Rz(a) D,  D = (p_ne + tau1 v_ne) - clone_k,  clone_k the clone of p_ne(t0).
// H: dp -> k Rz, dv -> k tau1 Rz, clone_k -> -k Rz, db_yaw -> k Rz' D, dk -> Rz D. So a fix at each end
// of a VO chain observes the heading bias (cross-track) and the scale (along-track).
// The camera tilt b (body axes) shifts what each frame sees by G b, G = L Rz(yaw) [0 1; -1 0] at that
// frame's heading and height (the fix model's H_b). A shift both frames share cancels; in a turn it
// does not: D is seen as D + (G1 - G0) b. At 800 m a 1 deg tilt moves the seen ground by 14 m, so a
// 90 deg turn adds 20 m to the VO chain through it. The filter's yaw error is common to both frames
// (the clone is a frame old), so G0 is taken at the current yaw less the turn since the clone:
//   G1 = L1 Rz(yaw) M,  G0 = L0 Rz(yaw - turn) M,  M = [0 1; -1 0],
//   h = k Rz(a) (D + (G1 - G0) b),  H_b = k Rz(a) (G1 - G0),
//   H_theta += k Rz(a) (L1 Rz(yaw) - L0 Rz(yaw - turn)) rot90 M b (d yaw / d dtheta)  (second order: turn x b).
// (A yaw error at t1 alone would move all of G1 b, 16 m per rad at 1 deg and 800 m, and drag the
// heading with every VO update.) L0 is the clone's (CloneSlot), turn the nominal yaw change since it;
// without a lever at both ends the term is left out.
// The camera time offset moves each end by t_cam times how fast its seen ground moves (v + c, see
// camera_pointing_rate_ne): D is seen as D + t_cam (v + c1 - g0), g0 the clone's (held),
//   H_t = k Rz(a) (v + c1 - g0),  H_v += k Rz(a) t_cam.
// On a straight leg v + c1 = g0 and it cancels; entering a turn it does not.
struct VoCameraGeometry {
  double lever1_m = 0.0;  // the camera's height above the ground at t1 (0: no tilt term)
  double turn_rad = 0.0;  // yaw(t1) - yaw(t0), held fixed in the linearization
  Vector2d pointing_rate1_ne_mps = Vector2d::Zero();  // c1, camera_pointing_rate_ne at t1
};
Vector2d vo_displacement_h(const NominalState& x, const Clones& clones, int slot, double tau1_s,
                           double heading_offset_used_rad, const VoCameraGeometry& camera = {});
Linearized<2> vo_displacement_model(const NominalState& x, const Clones& clones, int slot, const Vector2d& z_ne_m,
                                    const Eigen::Matrix2d& r_ne_m2, double tau1_s, double heading_offset_used_rad,
                                    const VoCameraGeometry& camera = {});

// --- Clone creation: c = p_ne + tau v_ne, as a linear function of the error state ---
Eigen::Matrix<double, kCloneDim, kAugSize> clone_jacobian(double tau_s);

// Euler-rate-to-global-rotation matrix E (dtheta = E d(roll, pitch, yaw)).
Eigen::Matrix3d euler_to_global_rotation(const geo::EulerRad& e);

}  // namespace orthonav::estimation::eskf
