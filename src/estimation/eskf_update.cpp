#include "estimation/eskf_update.hpp"

#include <cmath>

#include <Eigen/Cholesky>

#include "geo/attitude.hpp"

namespace orthonav::estimation::eskf {

template <int M>
UpdateResult<M> kalman_update(AugCov& p, const Eigen::Matrix<double, M, 1>& y,
                              const Eigen::Matrix<double, M, kAugSize>& h, const Eigen::Matrix<double, M, M>& r,
                              double gate_threshold) {
  using MatM = Eigen::Matrix<double, M, M>;
  using MatNM = Eigen::Matrix<double, kAugSize, M>;
  UpdateResult<M> out;
  const MatNM pht = p * h.transpose();
  MatM s = h * pht + r;
  s = (0.5 * (s + s.transpose())).eval();
  out.s = s;
  const Eigen::LLT<MatM> llt(s);
  if (llt.info() != Eigen::Success || !y.allFinite()) return out;
  out.nis = y.dot(llt.solve(y));
  if (!std::isfinite(out.nis)) return out;
  out.ok = true;
  if (!(out.nis <= gate_threshold)) {
    out.gated_out = true;
    return out;
  }
  const MatNM k = llt.solve(pht.transpose()).transpose();  // K = P H^T S^-1
  out.dx = k * y;
  if (!out.dx.allFinite()) {
    out.ok = false;
    return out;
  }
  p = p - k * pht.transpose() - pht * k.transpose() + k * s * k.transpose();
  p = (0.5 * (p + p.transpose())).eval();
  return out;
}

template UpdateResult<1> kalman_update<1>(AugCov&, const Eigen::Matrix<double, 1, 1>&,
                                          const Eigen::Matrix<double, 1, kAugSize>&, const Eigen::Matrix<double, 1, 1>&,
                                          double);
template UpdateResult<2> kalman_update<2>(AugCov&, const Eigen::Matrix<double, 2, 1>&,
                                          const Eigen::Matrix<double, 2, kAugSize>&, const Eigen::Matrix<double, 2, 2>&,
                                          double);
template UpdateResult<3> kalman_update<3>(AugCov&, const Eigen::Matrix<double, 3, 1>&,
                                          const Eigen::Matrix<double, 3, kAugSize>&, const Eigen::Matrix<double, 3, 3>&,
                                          double);

void shift_clone_yaws(Clones& clones, double dyaw_rad) {
  for (CloneSlot& c : clones) {
    if (c.active) c.yaw_rad = geo::wrap_pi(c.yaw_rad + dyaw_rad);
  }
}

void inject_correction(NominalState& x, Clones& clones, AugCov& p, const AugVector& dx) {
  const double yaw_before = geo::euler_from_quat(x.q_body_to_ned).yaw;
  x = inject(x, dx.head<err::kSize>());
  shift_clone_yaws(clones, geo::wrap_pi(geo::euler_from_quat(x.q_body_to_ned).yaw - yaw_before));
  for (int k = 0; k < kMaxClones; ++k) {
    if (!clones[k].active) continue;
    clones[k].p_ne_m += dx.segment<kCloneDim>(clone_slice(k).offset);
    // A velocity correction now is (to first order) one at the clone's frame too: its seen-ground rate
    // follows, so a VO interval's rate change stays what the IMU says it is, not the correction.
    clones[k].seen_ground_rate_ne_mps += dx.segment<2>(err::kV.offset);
  }
  const Eigen::Matrix3d g = Eigen::Matrix3d::Identity() + 0.5 * skew(dx.segment<3>(err::kTheta.offset));
  constexpr int T = err::kTheta.offset;
  p.middleRows<3>(T) = (g * p.middleRows<3>(T)).eval();
  p.middleCols<3>(T) = (p.middleCols<3>(T) * g.transpose()).eval();
}

}  // namespace orthonav::estimation::eskf
