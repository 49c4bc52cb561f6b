#include "estimation/eskf_propagation.hpp"

#include <algorithm>
#include <cmath>

#include "estimation/strapdown.hpp"

namespace orthonav::estimation::eskf {

namespace {

// The non-identity blocks of F (see error_transition).
struct TransitionBlocks {
  double dt;
  Eigen::Matrix3d a_theta;  // d(a_ned)/d(dtheta) = -[R f]x
  Eigen::Matrix3d a_ba;     // d(a_ned)/d(db_a)   = -R
  Eigen::Matrix3d th_bg;    // d(dtheta')/d(db_g) = -dt R J_l(w dt)
};

TransitionBlocks transition_blocks(const NominalState& x, const Vector3d& gyro, const Vector3d& accel, double dt) {
  TransitionBlocks b;
  b.dt = dt;
  const Eigen::Matrix3d r = x.q_body_to_ned.toRotationMatrix();
  const Vector3d f_ned = r * (accel - x.b_accel_mps2);
  b.a_theta = -skew(f_ned);
  b.a_ba = -r;
  b.th_bg = -dt * r * so3_left_jacobian((gyro - x.b_gyro_radps) * dt);
  return b;
}

}  // namespace

double AhrsTiltNoise::phi(double dt_s) const { return sigma_rad > 0.0 ? std::exp(-dt_s / std::max(tau_s, 1e-3)) : 1.0; }

double AhrsTiltNoise::step_variance(double dt_s) const {
  const double f = phi(dt_s);
  return sigma_rad * sigma_rad * (1.0 - f * f);
}

void decay_ahrs_tilt(NominalState& x, const AhrsTiltNoise& ahrs_tilt, double dt_s) {
  x.b_ahrs_tilt_rad *= ahrs_tilt.phi(dt_s);
}

NominalState propagate_nominal(const NominalState& x, const Vector3d& gyro_meas_radps,
                               const Vector3d& accel_meas_mps2, double dt_s) {
  NavState s{x.p_ned_m, x.v_ned_mps, x.q_body_to_ned};
  s = strapdown_step(s, gyro_meas_radps - x.b_gyro_radps, accel_meas_mps2 - x.b_accel_mps2, dt_s);
  NominalState y = x;
  y.p_ned_m = s.p_ned_m;
  y.v_ned_mps = s.v_ned_mps;
  y.q_body_to_ned = s.q_body_to_ned;
  return y;  // biases are constant over a step (their random walk lives in Q)
}

ErrCov error_transition(const NominalState& x, const Vector3d& gyro_meas_radps, const Vector3d& accel_meas_mps2,
                        double dt_s) {
  const TransitionBlocks b = transition_blocks(x, gyro_meas_radps, accel_meas_mps2, dt_s);
  const double h = 0.5 * dt_s * dt_s;
  ErrCov f = ErrCov::Identity();
  f.block<3, 3>(err::kP.offset, err::kV.offset) = dt_s * Eigen::Matrix3d::Identity();
  f.block<3, 3>(err::kP.offset, err::kTheta.offset) = h * b.a_theta;
  f.block<3, 3>(err::kP.offset, err::kBa.offset) = h * b.a_ba;
  f.block<3, 3>(err::kV.offset, err::kTheta.offset) = dt_s * b.a_theta;
  f.block<3, 3>(err::kV.offset, err::kBa.offset) = dt_s * b.a_ba;
  f.block<3, 3>(err::kTheta.offset, err::kBg.offset) = b.th_bg;
  return f;  // db_ahrs_tilt' = phi db_ahrs_tilt: the caller's AhrsTiltNoise (propagate_covariance)
}

ErrCov process_noise(const ImuNoise& n, const HeadingBiasNoise& heading, const VoScaleNoise& scale,
                     const CameraTiltNoise& tilt, const AhrsTiltNoise& ahrs_tilt, const CameraTimeNoise& time,
                     double dt_s) {
  const double qa = n.accel_noise_density_mps2_per_rthz * n.accel_noise_density_mps2_per_rthz;
  const double qg = n.gyro_noise_density_radps_per_rthz * n.gyro_noise_density_radps_per_rthz;
  const double qba = n.accel_bias_random_walk_mps2_per_rts * n.accel_bias_random_walk_mps2_per_rts;
  const double qbg = n.gyro_bias_random_walk_radps_per_rts * n.gyro_bias_random_walk_radps_per_rts;
  const Eigen::Matrix3d i3 = Eigen::Matrix3d::Identity();
  ErrCov q = ErrCov::Zero();
  // Isotropic noise: R n R^T = n, so no rotation is needed.
  q.block<3, 3>(err::kP.offset, err::kP.offset) = 0.25 * qa * dt_s * dt_s * dt_s * i3;
  q.block<3, 3>(err::kP.offset, err::kV.offset) = 0.5 * qa * dt_s * dt_s * i3;
  q.block<3, 3>(err::kV.offset, err::kP.offset) = 0.5 * qa * dt_s * dt_s * i3;
  q.block<3, 3>(err::kV.offset, err::kV.offset) = qa * dt_s * i3;
  q.block<3, 3>(err::kTheta.offset, err::kTheta.offset) = qg * dt_s * i3;
  q.block<3, 3>(err::kBa.offset, err::kBa.offset) = qba * dt_s * i3;
  q.block<3, 3>(err::kBg.offset, err::kBg.offset) = qbg * dt_s * i3;
  q(err::kBy.offset, err::kBy.offset) = heading.random_walk_rad_per_rts * heading.random_walk_rad_per_rts * dt_s;
  q(err::kK.offset, err::kK.offset) = scale.random_walk_per_rts * scale.random_walk_per_rts * dt_s;
  q.block<2, 2>(err::kCt.offset, err::kCt.offset) =
      tilt.random_walk_rad_per_rts * tilt.random_walk_rad_per_rts * dt_s * Eigen::Matrix2d::Identity();
  q.block<2, 2>(err::kAt.offset, err::kAt.offset) = ahrs_tilt.step_variance(dt_s) * Eigen::Matrix2d::Identity();
  q(err::kTc.offset, err::kTc.offset) = time.random_walk_s_per_rts * time.random_walk_s_per_rts * dt_s;
  return q;
}

void propagate_covariance(AugCov& p, const NominalState& x, const Vector3d& gyro_meas_radps,
                          const Vector3d& accel_meas_mps2, double dt_s, const ImuNoise& noise,
                          const HeadingBiasNoise& heading, const VoScaleNoise& scale, const CameraTiltNoise& tilt,
                          const AhrsTiltNoise& ahrs_tilt, const CameraTimeNoise& time) {
  constexpr int n = kAugSize;
  constexpr int P = err::kP.offset, V = err::kV.offset, T = err::kTheta.offset, A = err::kBa.offset,
                G = err::kBg.offset, Y = err::kBy.offset, K = err::kK.offset, C = err::kCt.offset,
                H = err::kAt.offset, D = err::kTc.offset;
  const double phi = ahrs_tilt.phi(dt_s);
  const TransitionBlocks b = transition_blocks(x, gyro_meas_radps, accel_meas_mps2, dt_s);
  const double h = 0.5 * dt_s * dt_s;
  const Eigen::Matrix3d p_th = h * b.a_theta, p_ba = h * b.a_ba, v_th = dt_s * b.a_theta, v_ba = dt_s * b.a_ba;

  // Rows: M = F * P[0:21, :] (all augmented columns, so the clone cross-covariance follows too).
  Eigen::Matrix<double, err::kSize, n> m;
  m.middleRows<3>(P) = p.middleRows<3>(P) + dt_s * p.middleRows<3>(V) + p_th * p.middleRows<3>(T) +
                       p_ba * p.middleRows<3>(A);
  m.middleRows<3>(V) = p.middleRows<3>(V) + v_th * p.middleRows<3>(T) + v_ba * p.middleRows<3>(A);
  m.middleRows<3>(T) = p.middleRows<3>(T) + b.th_bg * p.middleRows<3>(G);
  m.middleRows<3>(A) = p.middleRows<3>(A);
  m.middleRows<3>(G) = p.middleRows<3>(G);
  m.middleRows<1>(Y) = p.middleRows<1>(Y);
  m.middleRows<1>(K) = p.middleRows<1>(K);
  m.middleRows<2>(C) = p.middleRows<2>(C);
  m.middleRows<2>(H) = phi * p.middleRows<2>(H);
  m.middleRows<1>(D) = p.middleRows<1>(D);

  // Columns of the filter block: P_xx = M_xx * F^T.
  const auto mx = m.leftCols<err::kSize>();
  ErrCov pxx;
  pxx.middleCols<3>(P) = mx.middleCols<3>(P) + dt_s * mx.middleCols<3>(V) + mx.middleCols<3>(T) * p_th.transpose() +
                         mx.middleCols<3>(A) * p_ba.transpose();
  pxx.middleCols<3>(V) = mx.middleCols<3>(V) + mx.middleCols<3>(T) * v_th.transpose() +
                         mx.middleCols<3>(A) * v_ba.transpose();
  pxx.middleCols<3>(T) = mx.middleCols<3>(T) + mx.middleCols<3>(G) * b.th_bg.transpose();
  pxx.middleCols<3>(A) = mx.middleCols<3>(A);
  pxx.middleCols<3>(G) = mx.middleCols<3>(G);
  pxx.middleCols<1>(Y) = mx.middleCols<1>(Y);
  pxx.middleCols<1>(K) = mx.middleCols<1>(K);
  pxx.middleCols<2>(C) = mx.middleCols<2>(C);
  pxx.middleCols<2>(H) = phi * mx.middleCols<2>(H);
  pxx.middleCols<1>(D) = mx.middleCols<1>(D);
  pxx += process_noise(noise, heading, scale, tilt, ahrs_tilt, time, dt_s);

  p.topLeftCorner<err::kSize, err::kSize>() = 0.5 * (pxx + pxx.transpose());
  constexpr int nc = n - err::kSize;
  p.topRightCorner<err::kSize, nc>() = m.rightCols<nc>();
  p.bottomLeftCorner<nc, err::kSize>() = m.rightCols<nc>().transpose();
}

NominalState propagate_gap_nominal(const NominalState& x, double dt_s) {
  NominalState y = x;
  y.p_ned_m += x.v_ned_mps * dt_s;
  return y;
}

void propagate_gap_covariance(AugCov& p, double dt_s, const GapNoise& noise, const HeadingBiasNoise& heading,
                              const VoScaleNoise& scale, const CameraTiltNoise& tilt, const AhrsTiltNoise& ahrs_tilt,
                              const CameraTimeNoise& time) {
  // F: dp' = dp + dt dv, the AHRS tilt decays (everything else held); Q: unknown acceleration and
  // rotation rate held over dt.
  AugCov f = AugCov::Identity();
  f.block<3, 3>(err::kP.offset, err::kV.offset) = dt_s * Eigen::Matrix3d::Identity();
  f.block<2, 2>(err::kAt.offset, err::kAt.offset) *= ahrs_tilt.phi(dt_s);
  p = f * p * f.transpose();  // rare (gaps only): the dense product is fine here
  const double qa = noise.accel_sigma_mps2 * noise.accel_sigma_mps2;
  const double qr = noise.rate_sigma_radps * noise.rate_sigma_radps;
  for (int i = 0; i < 3; ++i) {
    p(err::kP.offset + i, err::kP.offset + i) += 0.25 * qa * dt_s * dt_s * dt_s * dt_s;
    p(err::kP.offset + i, err::kV.offset + i) += 0.5 * qa * dt_s * dt_s * dt_s;
    p(err::kV.offset + i, err::kP.offset + i) += 0.5 * qa * dt_s * dt_s * dt_s;
    p(err::kV.offset + i, err::kV.offset + i) += qa * dt_s * dt_s;
    p(err::kTheta.offset + i, err::kTheta.offset + i) += qr * dt_s * dt_s;
  }
  p(err::kBy.offset, err::kBy.offset) += heading.random_walk_rad_per_rts * heading.random_walk_rad_per_rts * dt_s;
  p(err::kK.offset, err::kK.offset) += scale.random_walk_per_rts * scale.random_walk_per_rts * dt_s;
  for (int i = 0; i < err::kCt.size; ++i)
    p(err::kCt.offset + i, err::kCt.offset + i) += tilt.random_walk_rad_per_rts * tilt.random_walk_rad_per_rts * dt_s;
  for (int i = 0; i < err::kAt.size; ++i) p(err::kAt.offset + i, err::kAt.offset + i) += ahrs_tilt.step_variance(dt_s);
  p(err::kTc.offset, err::kTc.offset) += time.random_walk_s_per_rts * time.random_walk_s_per_rts * dt_s;
  symmetrize(p);
}

void symmetrize(AugCov& p) {
  const AugCov s = 0.5 * (p + p.transpose());
  p = s;
}

}  // namespace orthonav::estimation::eskf
