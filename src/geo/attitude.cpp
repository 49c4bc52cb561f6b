#include "geo/attitude.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace orthonav::geo {

Eigen::Quaterniond quat_from_euler(const EulerRad& e) {
  return (Eigen::AngleAxisd(e.yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(e.pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(e.roll, Eigen::Vector3d::UnitX()))
      .normalized();
}

EulerRad euler_from_quat(const Eigen::Quaterniond& q_body_to_ned) {
  const Eigen::Matrix3d r = q_body_to_ned.normalized().toRotationMatrix();
  EulerRad e;
  e.pitch = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  e.roll = std::atan2(r(2, 1), r(2, 2));
  e.yaw = std::atan2(r(1, 0), r(0, 0));
  return e;
}

Eigen::Quaterniond quat_exp(const Eigen::Vector3d& rotvec_rad) {
  const double angle = rotvec_rad.norm();
  if (angle < 1e-12) {
    // Second-order series keeps the quaternion unit-norm for tiny rotations.
    return Eigen::Quaterniond(1.0, 0.5 * rotvec_rad.x(), 0.5 * rotvec_rad.y(), 0.5 * rotvec_rad.z()).normalized();
  }
  const double half = 0.5 * angle;
  const Eigen::Vector3d axis = rotvec_rad / angle;
  const double s = std::sin(half);
  return Eigen::Quaterniond(std::cos(half), axis.x() * s, axis.y() * s, axis.z() * s);
}

Eigen::Vector3d quat_log(const Eigen::Quaterniond& q_in) {
  Eigen::Quaterniond q = q_in.normalized();
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();
  const Eigen::Vector3d v = q.vec();
  const double s = v.norm();
  if (s < 1e-12) return 2.0 * v;
  const double angle = 2.0 * std::atan2(s, q.w());
  return v / s * angle;
}

double wrap_pi(double a) {
  constexpr double two_pi = 2.0 * std::numbers::pi;
  a = std::fmod(a + std::numbers::pi, two_pi);
  if (a <= 0.0) a += two_pi;
  return a - std::numbers::pi;
}

double deg2rad(double deg) { return deg * std::numbers::pi / 180.0; }
double rad2deg(double rad) { return rad * 180.0 / std::numbers::pi; }

}  // namespace orthonav::geo
