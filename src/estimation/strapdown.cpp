#include "estimation/strapdown.hpp"

#include "geo/attitude.hpp"

namespace orthonav::estimation {

NavState strapdown_step(const NavState& s, const Eigen::Vector3d& gyro_radps, const Eigen::Vector3d& accel_mps2,
                        double dt_s) {
  NavState n;
  const Eigen::Vector3d a_ned = s.q_body_to_ned * accel_mps2 + kGravityNed;
  n.p_ned_m = s.p_ned_m + s.v_ned_mps * dt_s + 0.5 * a_ned * dt_s * dt_s;
  n.v_ned_mps = s.v_ned_mps + a_ned * dt_s;
  n.q_body_to_ned = (s.q_body_to_ned * geo::quat_exp(gyro_radps * dt_s)).normalized();
  return n;
}

}  // namespace orthonav::estimation
