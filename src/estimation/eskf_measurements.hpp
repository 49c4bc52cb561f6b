// ESKF measurement models, pure maths: for each aid, the predicted observation h(x), the
// innovation y = z - h(x) and the Jacobian H = dh/d(dx) over the augmented error state (15 +
// clones, global attitude error), plus the nominal noise R. No bookkeeping, no gating here.
//
// Time alignment: a measurement at t_m is fused at the IMU epoch t_e <= t_m just before it;
// models that observe position take tau = t_m - t_e and predict p(t_m) ~= p + tau v. A camera frame
// stamped t_m was exposed t_cam later (the time-offset state): see camera_pointing_rate_ne.
// Camera measurements are of the nadir the matcher and VO fit (nadir_fit_gain).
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

// --- Where the matcher and VO find the nadir of a frame placed with the wrong attitude ---
// Both put the frame's pixels on the ground with the attitude they are given, relative to the camera's
// nadir, and fit a similarity through the ground points around the line of sight (cpu_matcher.cpp: the
// orthorectified frame against the map; visual_odometry.cpp: one frame's ground points against the
// previous one's); the nadir's image under that fit is the measurement. If the camera was truly turned
// by a small NED rotation e off the attitude used, a ground point at horizontal offset u from the nadir
// (height L) is placed at
//   u + L (e_e, -e_n) + e_d rot90 u  +  u (e_n u_e - e_e u_n) / L        (first order in e)
// that is, the level shift L (e_e, -e_n), a turn about the nadir (which the fit's rotation takes up
// whole) and a perspective term. A similarity fitted round the line of sight's ground point s = L r_ne / r_d
// (r = R e_z) takes the perspective term's value and slope there, and its image of the nadir moves by
//   W(s) L (e_e, -e_n),  W(s) = I - [s_n^2 - s_e^2, 2 s_n s_e; 2 s_n s_e, s_e^2 - s_n^2] / (2 L^2)
// (nadir_fit_gain): 1 - tan^2(phi)/2 across the wing at bank phi, 1 + tan^2(phi)/2 along it (0.83 and 1.17
// at 30 deg); I when level. Not 1/cos^2(phi), the line of sight's own sensitivity: the fit extrapolates
// from where the points are to the nadir. (The points' spread adds a few per cent; tests/eskf_test_support.hpp
// computes the fit exactly.) The camera tilt's shift, the filter's tilt error in a fix, VO's tilt term and
// the time offset's pointing rate below all go through W.
Eigen::Matrix2d nadir_fit_gain(const Vector2d& seen_offset_ne_m, double lever_m);
Eigen::Matrix2d nadir_fit_gain(const NominalState& x, double lever_m);  // at x's attitude (I with no lever)

// --- The camera time offset t_cam: what a frame shows is t_cam after its stamp ---
// The matcher and VO place a frame stamped t with the attitude at t, but it was exposed at t + t_cam:
// the aircraft had moved on by t_cam v and the camera had turned by t_cam w (w = R w_body, NED). By the
// fit above, the turn's roll/pitch part moves the found nadir at
//   c = W(s) L (w_e, -w_n)                                   (camera_pointing_rate_ne)
// and its yaw part w_d moves no nadir: it turns the frame about it. So a steady coordinated turn has
// c = 0 (w is all yaw), a roll into a turn does not. The turn is the rate's integral over [t, t + t_cam],
// so w is the gyro's mean there (Eskf::camera_body_rate_radps: the measurement waits for the IMU to cover
// it, CameraTimeNoise::rate_window_s; at least rate_smoothing_s wide, as one sample's noise would pull the
// estimate toward 0), and c is taken at the window's middle (R Exp(w t_cam / 2)). (Session 17 took the
// stamp's rate: a roll-in or pull-up starting inside the window was not foreseen, and 60 ms came out as
// 33-47 ms in test_eskf_camera_time.)
// A fix then sees p + t_cam (v + c) (H_t = v + c, H_v += t_cam; c held at the nominal), the matcher's
// heading yaw + t_cam psi', and VO, whose two frames are both placed with yaws t_cam psi' behind, its
// displacement turned by -t_cam psi' besides (vo_displacement_model). On a straight leg t_cam v is along
// the track like a pitch tilt L b_y; the roll-ins and roll-outs, the turns' heading and VO's turned
// displacement tell them apart. (Session 17: the line of sight's own rate, 1/cos^2 and its yaw part
// included, made 60 ms offsets on the simulated flights come out as 35 ms; with c, 51 ms.)
Vector2d camera_pointing_rate_ne(const NominalState& x, const Vector3d& rate_body_radps, double lever_m);
// The yaw rate of the 3-2-1 Euler angles: psi' = (w_y sin(roll) + w_z cos(roll)) / cos(pitch).
double yaw_rate_radps(const NominalState& x, const Vector3d& rate_body_radps);

// --- True heading (the satellite matcher's rotation between the orthorectified frame and the map) ---
// z = the camera's yaw at the frame's exposure; h = euler(q).yaw + t_cam psi' + y_b, H_theta = row 3 of
// E^-1, H_t = psi' (yaw_rate_radps, held), H_b = d y_b / d b (held). y_b is the camera tilt's turn of the
// frame as the matcher's similarity fit reads it (camera_tilt_yaw_row): the tilt's turn about the vertical,
// (R b)_d, less the perspective's, (s x f) / 2 with s = r_ne / r_d and f = [0 1; -1 0] (R b)_ne. Banked
// 30 deg, a pitch tilt b_y turns the camera by b_y sin(30) = b_y / 2 and the fit reads b_y / 4. Not biased by the AHRS: with the attitude aid's z_yaw - h_yaw = b_yaw this
// is what makes the heading bias observable.
double heading_h(const NominalState& x);
// d y_b / d b, and y_b itself (the camera tilt's turn of the footprint as the matcher's fit reads it).
Eigen::RowVector2d camera_tilt_yaw_row(const NominalState& x);
double camera_tilt_yaw_rad(const NominalState& x);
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
// e_z + dtheta x e_z: the fix moves by W L (dtheta_e, -dtheta_n) (global error, NED; small angles; W =
// nadir_fit_gain), H_theta[0:2] = W L [0 1; -1 0]. The nominal shift is zero (dtheta's mean is zero).
Vector2d position_ne_h(const NominalState& x, double tau_s);
Linearized<2> position_ne_model(const NominalState& x, const Vector2d& z_ne_m, const Eigen::Matrix2d& r_ne_m2,
                                double tau_s, const CameraPointing& pointing = {},
                                const Vector2d& pointing_rate_ne_mps = Vector2d::Zero());

// --- The camera tilt's shift of a satellite fix ---
// The matcher places the frame with the filter's attitude and the nominal mount. A camera tilted
// further by b = (about body x, about body y) looks along e_z + b x e_z, i.e. (b_y, -b_x) off nadir
// in body (forward, right), so the fix lands, at lever L (the camera's height above the ground):
//   s = W L [0 1; -1 0] (R (b_x, b_y, 0))_ne  on (north, east)   (W = nadir_fit_gain at the attitude, held)
// (level: W = I, R = Rz(yaw), s = L Rz(yaw) (b_y, -b_x)). Banked by phi the tilt's axes turn with the
// wings: about the wing a pitch tilt moves the nadir cos(phi) (1 + tan^2(phi)/2) L b_y along the track,
// 1.01 L at 30 deg, a roll tilt (1 - tan^2(phi)/2) L b_x across it. H_b = W L [0 1; -1 0] R_ne,xy,
// H_theta = -W L [0 1; -1 0] [R b x]_ne. Its direction turns with the heading while a map offset does not:
// fixes at different headings separate the two. gain: W (default: nadir_fit_gain(x, lever)).
Vector2d camera_tilt_shift_ne(const NominalState& x, double camera_lever_m);
Vector2d camera_tilt_shift_ne(const NominalState& x, double camera_lever_m, const Eigen::Matrix2d& gain);
// A clone's G0 in its heading's axes, Rz(-yaw) W L [0 1; -1 0] (R)_ne,xy (zero without a lever).
Eigen::Matrix2d vo_clone_tilt_jacobian(const NominalState& x, double camera_lever_m);

// --- Visual odometry: ground-plane displacement over [t0, t1] ---
// VO measures the displacement in the camera's heading frame, scaled by k (its focal and height
// errors), and the caller rotates it into NED with the AHRS yaw minus the heading bias b_used it
// corrected. The AHRS yaw is the true yaw plus b, so the rotation it used is off by a = b - b_used:
//   z = k Rz(a) (p_ne(t1) - p_ne(t0)),  Rz(a) = [cos a, -sin a; sin a, cos a] on (north, east);
//   h = k Rz(a) D,  D = (p_ne + tau1 v_ne) - clone_k,  clone_k the clone of p_ne(t0).
// H: dp -> k Rz, dv -> k tau1 Rz, clone_k -> -k Rz, db_yaw -> k Rz' D, dk -> Rz D. So a fix at each end
// of a VO chain observes the heading bias (cross-track) and the scale (along-track).
// The camera tilt b (body axes) shifts what each frame sees by G b, G = W L [0 1; -1 0] R_ne,xy at that
// frame's attitude, height and nadir_fit_gain W (the fix model's H_b; W held, the clone's its own). A shift both frames share cancels; in a turn it
// does not: D is seen as D + (G1 - G0) b. At 800 m a 1 deg tilt moves the seen ground by 14 m, so a
// 90 deg turn adds 20 m to the VO chain through it. The filter's yaw error is common to both frames
// (the clone is a frame old), so G0 is taken at the current yaw less the turn since the clone:
//   G1 = W1 L1 M R1_ne,xy,  G0 = W0 Rz(yaw - turn) G0_body,  M = [0 1; -1 0], G0_body the clone's
//   (vo_clone_tilt_jacobian: its L M R_ne,xy in its own heading's axes), W0 = vo_clone_nadir_gain,
//   h = k Rz(a) (D + (G1 - G0) b),  H_b = k Rz(a) (G1 - G0),
//   H_theta += k Rz(a) (-W1 L1 M [R1 b x]_ne - rot90 G0 b (d yaw / d dtheta))  (second order: turn x b).
// (A yaw error at t1 alone would move all of G1 b, 16 m per rad at 1 deg and 800 m, and drag the
// heading with every VO update.) L0 is the clone's (CloneSlot), turn the nominal yaw change since it;
// without a lever at both ends the term is left out.
// The camera time offset moves each end by t_cam times how fast its found nadir moves (v + c, see
// camera_pointing_rate_ne), and the yaw both frames were placed behind turns the pair's coordinates:
//   D_seen = M D + t_cam (v + c1 - g0),  M = I - (t_cam psi' + y_b) rot90,  g0 the clone's v + c (held),
// y_b the camera tilt's turn (camera_tilt_yaw_row at t1, held; only with the tilt term: H_b -= k Rz(a)
// rot90 D d y_b / d b),
//   H_t = k Rz(a) (v + c1 - g0 - psi' rot90 D),  H_p = -H_clone = k Rz(a) M,  H_v = k Rz(a) (tau1 M + t_cam).
// On a straight leg v + c1 = g0 and psi' = 0: it cancels. In a steady turn t_cam (v1 - v0) and the turn of D
// cancel too (a steady turn looks the same a little later); entering and leaving turns they do not.
struct VoCameraGeometry {
  double lever1_m = 0.0;  // the camera's height above the ground at t1 (0: no tilt term)
  double turn_rad = 0.0;  // yaw(t1) - yaw(t0), held fixed in the linearization
  Vector2d pointing_rate1_ne_mps = Vector2d::Zero();  // c1, camera_pointing_rate_ne at t1
  double yaw_rate1_radps = 0.0;                        // psi' at t1 (yaw_rate_radps)
  Eigen::Matrix2d nadir_gain1 = Eigen::Matrix2d::Identity();  // nadir_fit_gain at t1
  Eigen::Matrix2d nadir_gain0 = Eigen::Matrix2d::Identity();  // the clone's, vo_clone_nadir_gain
  Eigen::RowVector2d tilt_yaw_row1 = Eigen::RowVector2d::Zero();  // camera_tilt_yaw_row at t1
};
// The clone frame's nadir_fit_gain where VO's points lie in it: round t1's line of sight, s1 + D off the
// clone's nadir, not round its own (a turn moves the line of sight tens of metres between frames, and the
// gain's slope across them is the tilt's perspective: 1 m at 1 deg, 38 deg of bank and 800 m).
Eigen::Matrix2d vo_clone_nadir_gain(const NominalState& x, double lever1_m, double lever0_m, const Vector2d& d_ne_m);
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
