// The ESKF measurement update, pure maths: innovation covariance, chi-square test, gain, Joseph-
// form covariance update over the augmented state (filter + clones), and the error injection with
// the ESKF reset Jacobian. The caller (Eskf) does the bookkeeping and decides what to fuse.
#pragma once

#include "estimation/eskf_state.hpp"

namespace orthonav::estimation::eskf {

template <int M>
struct UpdateResult {
  bool ok = false;          // false: S not positive definite or non-finite result; nothing changed
  bool gated_out = false;   // true: nis above the gate; P unchanged
  double nis = 0.0;         // y^T S^-1 y
  Eigen::Matrix<double, M, M> s = Eigen::Matrix<double, M, M>::Zero();  // innovation covariance
  AugVector dx = AugVector::Zero();  // correction to inject (when fused)
};

// If nis <= gate_threshold: P <- (I - K H) P (I - K H)^T + K R K^T with K = P H^T S^-1,
// evaluated as P - K (H P) - (H P)^T K^T + K S K^T (algebraically the Joseph form for any K,
// O(n^2 m)), symmetrised; dx = K y. Pass +infinity to disable the gate.
template <int M>
UpdateResult<M> kalman_update(AugCov& p, const Eigen::Matrix<double, M, 1>& y,
                              const Eigen::Matrix<double, M, kAugSize>& h, const Eigen::Matrix<double, M, M>& r,
                              double gate_threshold);

// x <- x (+) dx, active clones += their slots, then the ESKF reset for the global angle error:
// dtheta+ = G (dtheta - dtheta_hat), G = I + [dtheta_hat]x / 2 (Sola 2017, §7.2), P <- G P G^T.
void inject_correction(NominalState& x, Clones& clones, AugCov& p, const AugVector& dx);
// A correction of the nominal yaw is taken as common to the clones' frames (a frame old): their
// yaws move with it, so the turn since a clone (VO's camera-tilt term) is the turn flown, not the
// correction (a 6 deg heading correction over the first seconds would read as a 2 deg/s turn).
void shift_clone_yaws(Clones& clones, double dyaw_rad);

extern template UpdateResult<1> kalman_update<1>(AugCov&, const Eigen::Matrix<double, 1, 1>&,
                                                 const Eigen::Matrix<double, 1, kAugSize>&,
                                                 const Eigen::Matrix<double, 1, 1>&, double);
extern template UpdateResult<2> kalman_update<2>(AugCov&, const Eigen::Matrix<double, 2, 1>&,
                                                 const Eigen::Matrix<double, 2, kAugSize>&,
                                                 const Eigen::Matrix<double, 2, 2>&, double);
extern template UpdateResult<3> kalman_update<3>(AugCov&, const Eigen::Matrix<double, 3, 1>&,
                                                 const Eigen::Matrix<double, 3, kAugSize>&,
                                                 const Eigen::Matrix<double, 3, 3>&, double);

}  // namespace orthonav::estimation::eskf
