// The error-state Kalman filter's state layout: the 23-element nominal state, the 22-element error
// state and the VO position clones that extend it. The ONE source of truth for every index used by
// propagation, measurement models, the history buffer and the tests.
//
// Attitude error convention: GLOBAL (NED-frame) angle error, q_true = Exp(dtheta) (x) q_nominal
// (Sola, "Quaternion kinematics for the error-state Kalman filter", 2017, §7). dtheta_z is then
// the heading error about NED down, and every Jacobian in eskf_propagation / eskf_measurements
// uses this convention.
#pragma once

#include <array>
#include <cstdint>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace orthonav::estimation::eskf {

// A contiguous block of a state vector.
struct Slice {
  int offset;
  int size;
  constexpr int end() const { return offset + size; }
};

// ---- Nominal state (23) --------------------------------------------------------------------
// index  element           frame / unit
//  0..2  p_ned_m           position in the local NED frame anchored at the start-up fix, m
//  3..5  v_ned_mps         velocity in NED, m/s
//  6..9  q_body_to_ned     Hamilton unit quaternion (w, x, y, z), body FRD -> NED
// 10..12 b_accel_mps2      accelerometer bias, body FRD, m/s^2 (measured = true + bias + noise)
// 13..15 b_gyro_radps      gyro bias, body FRD, rad/s
// 16     b_ahrs_yaw_rad    the autopilot's heading bias: its reported yaw minus the true yaw, rad
//                          (compass/AHRS error without GPS; observed against the matcher's yaw)
// 17     k_vo              VO's scale: its measured ground displacement over the true one (focal-length
//                          calibration and height-above-ground errors; observed between satellite fixes)
// 18..19 b_cam_tilt_rad    the camera's tilt that the filter's attitude and the nominal mount miss: small
//                          rotations about body x (roll) and y (pitch), rad (mount misalignment, the
//                          autopilot attitude's slow error); observed by satellite fixes at other headings
// 20..21 b_ahrs_tilt_rad   the autopilot's slow roll/pitch error: its reported roll, pitch minus the true
//                          ones, rad (a Gauss-Markov process: AHRS tilt error without GPS velocity, e.g.
//                          after turns); observed through the gravity a wrong tilt leaks into the
//                          velocity that VO and fixes see, and the camera lever of each fix
// 22     t_cam_s           the camera's exposure time minus its frame timestamp, s (clock offset, driver
//                          and exposure latency the camera config did not remove); observed where the
//                          camera's roll/pitch changes fast (roll-ins and roll-outs), by the turns' headings
//                          and VO's turned displacement (eskf_measurements.hpp, camera_pointing_rate_ne)
namespace nominal {
inline constexpr Slice kP{0, 3};
inline constexpr Slice kV{3, 3};
inline constexpr Slice kQ{6, 4};
inline constexpr Slice kBa{10, 3};
inline constexpr Slice kBg{13, 3};
inline constexpr Slice kBy{16, 1};
inline constexpr Slice kK{17, 1};
inline constexpr Slice kCt{18, 2};
inline constexpr Slice kAt{20, 2};
inline constexpr Slice kTc{22, 1};
inline constexpr int kSize = 23;
static_assert(kP.offset == 0 && kP.end() == kV.offset && kV.end() == kQ.offset && kQ.end() == kBa.offset &&
                  kBa.end() == kBg.offset && kBg.end() == kBy.offset && kBy.end() == kK.offset &&
                  kK.end() == kCt.offset && kCt.end() == kAt.offset && kAt.end() == kTc.offset &&
                  kTc.end() == kSize,
              "nominal slices must tile the 23-element state");
}  // namespace nominal

// ---- Error state (22) ----------------------------------------------------------------------
// index  element           frame / unit
//  0..2  dp_ned_m          position error, NED, m
//  3..5  dv_ned_mps        velocity error, NED, m/s
//  6..8  dtheta_ned_rad    attitude error, GLOBAL (NED) small rotation vector, rad
//  9..11 db_accel_mps2     accelerometer-bias error, body FRD, m/s^2
// 12..14 db_gyro_radps     gyro-bias error, body FRD, rad/s
// 15     db_ahrs_yaw_rad   AHRS heading-bias error, rad (a random walk)
// 16     dk_vo             VO scale error, dimensionless (a random walk)
// 17..18 db_cam_tilt_rad   camera tilt error about body x, y, rad (a random walk)
// 19..20 db_ahrs_tilt_rad  AHRS roll/pitch-error error, rad (first-order Gauss-Markov)
// 21     dt_cam_s          camera time-offset error, s (a random walk)
namespace err {
inline constexpr Slice kP{0, 3};
inline constexpr Slice kV{3, 3};
inline constexpr Slice kTheta{6, 3};
inline constexpr Slice kBa{9, 3};
inline constexpr Slice kBg{12, 3};
inline constexpr Slice kBy{15, 1};
inline constexpr Slice kK{16, 1};
inline constexpr Slice kCt{17, 2};
inline constexpr Slice kAt{19, 2};
inline constexpr Slice kTc{21, 1};
inline constexpr int kSize = 22;
static_assert(kP.offset == 0 && kP.end() == kV.offset && kV.end() == kTheta.offset &&
                  kTheta.end() == kBa.offset && kBa.end() == kBg.offset && kBg.end() == kBy.offset &&
                  kBy.end() == kK.offset && kK.end() == kCt.offset && kCt.end() == kAt.offset &&
                  kAt.end() == kTc.offset && kTc.end() == kSize,
              "error slices must tile the 22-element error state");
static_assert(kSize == nominal::kSize - 1, "the quaternion's 4 parameters carry 3 degrees of freedom");
}  // namespace err

// ---- VO clones (stochastic cloning) -----------------------------------------------------------
// A clone is a copy of the horizontal position p_ne(t0) at a camera-frame time t0, kept in the
// covariance with its correlations so a VO displacement p_ne(t1) - p_ne(t0) can be fused exactly.
// Clone k occupies augmented indices 22 + 2k .. 22 + 2k + 1 (north, east; NED metres).
inline constexpr int kMaxClones = 4;
inline constexpr int kCloneDim = 2;
inline constexpr int kAugSize = err::kSize + kMaxClones * kCloneDim;  // 30
constexpr Slice clone_slice(int k) { return {err::kSize + kCloneDim * k, kCloneDim}; }
static_assert(clone_slice(kMaxClones - 1).end() == kAugSize, "clone slots must end the augmented state");

using Vector2d = Eigen::Vector2d;
using Vector3d = Eigen::Vector3d;
using NominalVector = Eigen::Matrix<double, nominal::kSize, 1>;
using ErrVector = Eigen::Matrix<double, err::kSize, 1>;
using ErrCov = Eigen::Matrix<double, err::kSize, err::kSize>;
using AugVector = Eigen::Matrix<double, kAugSize, 1>;
using AugCov = Eigen::Matrix<double, kAugSize, kAugSize>;

struct NominalState {
  Vector3d p_ned_m = Vector3d::Zero();
  Vector3d v_ned_mps = Vector3d::Zero();
  Eigen::Quaterniond q_body_to_ned = Eigen::Quaterniond::Identity();
  Vector3d b_accel_mps2 = Vector3d::Zero();
  Vector3d b_gyro_radps = Vector3d::Zero();
  double b_ahrs_yaw_rad = 0.0;
  double k_vo = 1.0;
  Eigen::Vector2d b_cam_tilt_rad = Eigen::Vector2d::Zero();  // (about body x, about body y)
  Eigen::Vector2d b_ahrs_tilt_rad = Eigen::Vector2d::Zero();  // (roll, pitch)
  double t_cam_s = 0.0;
};

struct CloneSlot {
  bool active = false;
  double t_s = 0.0;                  // the camera-frame time the clone stands for
  Vector2d p_ne_m = Vector2d::Zero();  // estimate of p_ne(t_s), refined by later updates
  // The nominal yaw and the camera's height above the ground at that frame: a later VO interval from
  // it sees the camera tilt's shift change as the aircraft turns (eskf_measurements.hpp). Height 0:
  // not given, that VO has no tilt term.
  double yaw_rad = 0.0;
  double camera_lever_m = 0.0;
  // How fast the ground the camera saw then was moving (velocity plus pointing rate, held at the
  // clone's nominal): a camera time offset moves both ends of a VO interval by it (eskf_measurements.hpp).
  Vector2d seen_ground_rate_ne_mps = Vector2d::Zero();
  // The camera tilt's shift of that frame per unit of tilt, in its heading's axes (vo_clone_tilt_jacobian).
  Eigen::Matrix2d tilt_jacobian_body = Eigen::Matrix2d::Zero();
};
using Clones = std::array<CloneSlot, kMaxClones>;

NominalVector to_vector(const NominalState& x);
NominalState from_vector(const NominalVector& v);  // normalises the quaternion

// x (+) dx: p += dp, v += dv, q = Exp(dtheta) (x) q, biases (and the heading bias, VO scale, camera tilt,
// AHRS tilt, camera time offset) += d.
NominalState inject(const NominalState& x, const ErrVector& dx);
// a (-) b: the error that takes b to a (inverse of inject, exact for the rotation part).
ErrVector difference(const NominalState& a, const NominalState& b);

// Skew-symmetric matrix: skew(a) * b = a x b.
Eigen::Matrix3d skew(const Vector3d& a);
// Left Jacobian of SO(3): Exp(phi + d) ~= Exp(J_l(phi) d) Exp(phi).
Eigen::Matrix3d so3_left_jacobian(const Vector3d& phi);

}  // namespace orthonav::estimation::eskf
