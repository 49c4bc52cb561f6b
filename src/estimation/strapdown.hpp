// Strapdown inertial mechanisation in a local NED tangent frame (flat, non-rotating: adequate for
// the few-km, few-minute scale between satellite anchors). The simulator generates its IMU so
// that this exact discretisation reproduces its trajectory; the filter's prediction uses it too.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace orthonav::estimation {

inline constexpr double kGravityMps2 = 9.80665;
inline const Eigen::Vector3d kGravityNed{0.0, 0.0, kGravityMps2};

struct NavState {
  Eigen::Vector3d p_ned_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d v_ned_mps = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q_body_to_ned = Eigen::Quaterniond::Identity();
};

// One step over [t_k, t_k + dt] with the IMU sample held constant over the interval:
//   a_ned   = R(q_k) * accel_body + g_ned
//   p_{k+1} = p_k + v_k dt + a_ned dt^2 / 2
//   v_{k+1} = v_k + a_ned dt
//   q_{k+1} = q_k (x) exp(gyro_body dt)
NavState strapdown_step(const NavState& s, const Eigen::Vector3d& gyro_radps, const Eigen::Vector3d& accel_mps2,
                        double dt_s);

}  // namespace orthonav::estimation
