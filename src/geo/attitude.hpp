// Attitude conventions used everywhere in orthonav: body frame FRD, navigation frame NED,
// Euler angles 3-2-1 (yaw, pitch, roll) as ArduPilot reports them, Hamilton quaternions (Eigen).
#pragma once

#include <Eigen/Geometry>

namespace orthonav::geo {

struct EulerRad {
  double roll = 0.0;
  double pitch = 0.0;
  double yaw = 0.0;
};

// q_body_to_ned = Rz(yaw) * Ry(pitch) * Rx(roll).
Eigen::Quaterniond quat_from_euler(const EulerRad& e);
EulerRad euler_from_quat(const Eigen::Quaterniond& q_body_to_ned);

// Exponential map of a rotation vector (rad) to a unit quaternion; exact, safe at zero.
Eigen::Quaterniond quat_exp(const Eigen::Vector3d& rotvec_rad);
// Inverse of quat_exp: the rotation vector of q (shortest, |angle| <= pi).
Eigen::Vector3d quat_log(const Eigen::Quaterniond& q);

// Wrap an angle to (-pi, pi].
double wrap_pi(double angle_rad);
double deg2rad(double deg);
double rad2deg(double rad);

}  // namespace orthonav::geo
