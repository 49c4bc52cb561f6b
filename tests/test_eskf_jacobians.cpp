// ESKF maths against numerical differentiation: the propagation's F and Q, the block-sparse
// covariance propagation against the dense products, and every measurement model's H.
#include <gtest/gtest.h>

#include <numbers>
#include <random>

#include "eskf_test_support.hpp"
#include "estimation/chi_square.hpp"
#include "estimation/eskf_measurements.hpp"
#include "estimation/eskf_propagation.hpp"

using namespace eskf_test;

namespace {

// A representative state: banked, pitched, turning, with biases.
NominalState sample_state(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  NominalState x;
  x.p_ned_m = Eigen::Vector3d(1200.0 * u(rng), -800.0 * u(rng), -400.0 + 10.0 * u(rng));
  x.v_ned_mps = Eigen::Vector3d(20.0 * u(rng), 20.0 * u(rng), 2.0 * u(rng));
  x.q_body_to_ned = geo::quat_from_euler({0.5 * u(rng), 0.2 * u(rng), 3.0 * u(rng)});
  x.b_accel_mps2 = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 0.1;
  x.b_gyro_radps = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 0.002;
  x.b_ahrs_yaw_rad = 0.05 * u(rng);
  x.k_vo = 1.0 + 0.03 * u(rng);
  x.b_ahrs_tilt_rad = Eigen::Vector2d(u(rng), u(rng)) * 0.008;
  return x;
}

Eigen::Vector3d sample_gyro(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  return Eigen::Vector3d(0.3 * u(rng), 0.2 * u(rng), 0.4 * u(rng));
}

Eigen::Vector3d sample_accel(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  return Eigen::Vector3d(1.5 * u(rng), 2.0 * u(rng), -9.81 + 3.0 * u(rng));
}

AugCov random_spd(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Matrix<double, kAugSize, kAugSize> a;
  for (int i = 0; i < kAugSize; ++i)
    for (int j = 0; j < kAugSize; ++j) a(i, j) = n(rng);
  return a * a.transpose() + AugCov::Identity();
}

ErrVector unit(int j, double eps) {
  ErrVector d = ErrVector::Zero();
  d(j) = eps;
  return d;
}

}  // namespace

TEST(EskfJacobian, PropagationTransitionMatchesNumericalDerivative) {
  // GIVEN random manoeuvring states and IMU samples at 200 Hz and 50 Hz
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const NominalState x = sample_state(rng);
    const Eigen::Vector3d g = sample_gyro(rng), a = sample_accel(rng);
    const double dt = trial % 2 ? 0.005 : 0.02;
    // WHEN F is compared column by column with central differences of the nominal mechanisation
    const ErrCov f = error_transition(x, g, a, dt);
    const NominalState x1 = propagate_nominal(x, g, a, dt);
    for (int j = 0; j < err::kSize; ++j) {
      const double eps = j >= err::kTheta.offset ? 1e-6 : 1e-4;
      const ErrVector dp = difference(propagate_nominal(inject(x, unit(j, eps)), g, a, dt), x1);
      const ErrVector dm = difference(propagate_nominal(inject(x, unit(j, -eps)), g, a, dt), x1);
      const ErrVector col = (dp - dm) / (2.0 * eps);
      // THEN they agree to numerical precision (relative to the column's size)
      EXPECT_LT((col - f.col(j)).norm(), 1e-6 * std::max(1.0, f.col(j).norm())) << "trial " << trial << " col " << j;
    }
  }
}

TEST(EskfJacobian, ProcessNoiseIsTheHeldSampleNoiseThroughTheMechanisation) {
  // Q must equal G Sigma G^T with G the derivative of one step w.r.t. the IMU sample and
  // Sigma = density^2 / dt (a held white sample), plus the bias random walks.
  std::mt19937_64 rng(11);
  const ImuNoise n;
  const HeadingBiasNoise hn;
  const VoScaleNoise kn;
  const CameraTiltNoise tn;
  const CameraTimeNoise cn{0.05, 2.0e-4};
  const NominalState x = sample_state(rng);
  const Eigen::Vector3d g = sample_gyro(rng), a = sample_accel(rng);
  const double dt = 0.005;
  const NominalState x1 = propagate_nominal(x, g, a, dt);
  Eigen::Matrix<double, err::kSize, 6> jac;
  for (int j = 0; j < 6; ++j) {
    const double eps = 1e-6;
    Eigen::Vector3d dg = Eigen::Vector3d::Zero(), da = Eigen::Vector3d::Zero();
    (j < 3 ? da : dg)(j % 3) = eps;
    const ErrVector dp = difference(propagate_nominal(x, g + dg, a + da, dt), x1);
    const ErrVector dm = difference(propagate_nominal(x, g - dg, a - da, dt), x1);
    jac.col(j) = (dp - dm) / (2.0 * eps);
  }
  Eigen::Matrix<double, 6, 1> var;
  var.head<3>().setConstant(n.accel_noise_density_mps2_per_rthz * n.accel_noise_density_mps2_per_rthz / dt);
  var.tail<3>().setConstant(n.gyro_noise_density_radps_per_rthz * n.gyro_noise_density_radps_per_rthz / dt);
  ErrCov expected = jac * var.asDiagonal() * jac.transpose();
  expected.block<3, 3>(9, 9) += std::pow(n.accel_bias_random_walk_mps2_per_rts, 2) * dt * Eigen::Matrix3d::Identity();
  expected.block<3, 3>(12, 12) += std::pow(n.gyro_bias_random_walk_radps_per_rts, 2) * dt * Eigen::Matrix3d::Identity();
  expected(err::kBy.offset, err::kBy.offset) += std::pow(hn.random_walk_rad_per_rts, 2) * dt;
  expected(err::kK.offset, err::kK.offset) += std::pow(kn.random_walk_per_rts, 2) * dt;
  expected.block<2, 2>(err::kCt.offset, err::kCt.offset) +=
      std::pow(tn.random_walk_rad_per_rts, 2) * dt * Eigen::Matrix2d::Identity();
  // Gauss-Markov: b' = exp(-dt/tau) b + w keeps the stationary variance, sigma^2 = phi^2 sigma^2 + q.
  const AhrsTiltNoise an{0.006, 45.0};
  const double phi = std::exp(-dt / an.tau_s);
  expected.block<2, 2>(err::kAt.offset, err::kAt.offset) +=
      an.sigma_rad * an.sigma_rad * (1.0 - phi * phi) * Eigen::Matrix2d::Identity();
  expected(err::kTc.offset, err::kTc.offset) += std::pow(cn.random_walk_s_per_rts, 2) * dt;
  const ErrCov q = process_noise(n, hn, kn, tn, an, cn, dt);
  // Relative agreement; the O(|w dt|^2) left-Jacobian term in the gyro block is below 1e-4.
  EXPECT_LT((q - expected).norm(), 1e-4 * q.norm());
  // Positive semi-definite (the p-v block is exactly rank 3: one held sample drives both).
  const auto eig = Eigen::SelfAdjointEigenSolver<ErrCov>(q).eigenvalues();
  EXPECT_GE(eig.minCoeff(), -1e-12 * eig.maxCoeff());
}

TEST(EskfJacobian, BlockSparseCovariancePropagationEqualsDenseProducts) {
  std::mt19937_64 rng(3);
  const ImuNoise n;
  const HeadingBiasNoise hn;
  const VoScaleNoise kn;
  const CameraTiltNoise tn;
  const AhrsTiltNoise an{0.006, 2.0};  // a short tau, so the decay is well above rounding
  const CameraTimeNoise cn{0.05, 2.0e-4};
  for (int trial = 0; trial < 10; ++trial) {
    const NominalState x = sample_state(rng);
    const Eigen::Vector3d g = sample_gyro(rng), a = sample_accel(rng);
    const AugCov p0 = random_spd(rng);
    AugCov f = AugCov::Identity();
    f.topLeftCorner<err::kSize, err::kSize>() = error_transition(x, g, a, 0.005);
    f.block<2, 2>(err::kAt.offset, err::kAt.offset) *= an.phi(0.005);
    AugCov expected = f * p0 * f.transpose();
    expected.topLeftCorner<err::kSize, err::kSize>() += process_noise(n, hn, kn, tn, an, cn, 0.005);
    AugCov p = p0;
    propagate_covariance(p, x, g, a, 0.005, n, hn, kn, tn, an, cn);
    EXPECT_LT((p - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.cwiseAbs().maxCoeff());
  }
}

template <int M, class H>
void expect_jacobian(const NominalState& x, const Clones& clones, const Eigen::Matrix<double, M, kAugSize>& jac, H h,
                     double tol, const char* what) {
  // Numerical derivative over the augmented error state (clones perturbed in their NE slots).
  for (int j = 0; j < kAugSize; ++j) {
    const double eps = j >= err::kTheta.offset && j < err::kTheta.end() ? 1e-7 : 1e-5;
    auto eval = [&](double e) {
      NominalState xp = x;
      Clones cp = clones;
      if (j < err::kSize) {
        xp = inject(x, unit(j, e));
      } else {
        const int k = (j - err::kSize) / kCloneDim;
        cp[k].p_ne_m((j - err::kSize) % kCloneDim) += e;
      }
      return h(xp, cp);
    };
    const Eigen::Matrix<double, M, 1> col = (eval(eps) - eval(-eps)) / (2.0 * eps);
    EXPECT_LT((col - jac.col(j)).norm(), tol * std::max(1.0, jac.col(j).norm())) << what << " column " << j;
  }
}

TEST(EskfJacobian, AttitudeModel) {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    const NominalState x = sample_state(rng);
    const Eigen::Vector3d h0 = attitude_h(x);
    const Linearized<3> lin =
        attitude_model(x, {h0(0) + 0.01, h0(1) - 0.01, h0(2) + 0.02}, Eigen::Vector3d(0.01, 0.01, 0.03));
    ASSERT_TRUE(lin.ok);
    EXPECT_NEAR(lin.y(0), 0.01, 1e-12);
    expect_jacobian<3>(x, Clones{}, lin.h, [](const NominalState& s, const Clones&) { return attitude_h(s); }, 1e-6,
                       "attitude");
  }
  // Gimbal lock is refused, not linearised.
  NominalState up;
  up.q_body_to_ned = geo::quat_from_euler({0.0, 1.5, 0.0});
  EXPECT_FALSE(attitude_model(up, {0.0, 1.5, 0.0}, Eigen::Vector3d::Ones()).ok);
}

TEST(EskfJacobian, AttitudeModelSeesTheHeadingBiasInYawOnly) {
  // The AHRS reports true yaw + b_yaw: d(yaw)/d(db_yaw) = 1, roll and pitch do not depend on it.
  std::mt19937_64 rng(23);
  const NominalState x = sample_state(rng);
  const Linearized<3> lin = attitude_model(x, {0.0, 0.0, 0.0}, Eigen::Vector3d::Ones());
  ASSERT_TRUE(lin.ok);
  EXPECT_EQ(lin.h(0, err::kBy.offset), 0.0);
  EXPECT_EQ(lin.h(1, err::kBy.offset), 0.0);
  EXPECT_EQ(lin.h(2, err::kBy.offset), 1.0);
  NominalState biased = x;
  biased.b_ahrs_yaw_rad += 0.03;
  EXPECT_NEAR(geo::wrap_pi(attitude_h(biased)(2) - attitude_h(x)(2)), 0.03, 1e-12);
}

TEST(EskfJacobian, AttitudeModelSeesTheSlowTiltErrorInRollAndPitchOnly) {
  // The AHRS reports true roll + b_roll, true pitch + b_pitch; its yaw does not depend on them.
  std::mt19937_64 rng(37);
  const NominalState x = sample_state(rng);
  const Linearized<3> lin = attitude_model(x, {0.0, 0.0, 0.0}, Eigen::Vector3d::Ones());
  ASSERT_TRUE(lin.ok);
  const Eigen::Matrix<double, 3, 2> h_at = lin.h.block<3, 2>(0, err::kAt.offset);
  EXPECT_EQ(h_at, (Eigen::Matrix<double, 3, 2>() << 1.0, 0.0, 0.0, 1.0, 0.0, 0.0).finished());
  NominalState biased = x;
  biased.b_ahrs_tilt_rad += Eigen::Vector2d(0.004, -0.002);
  const Eigen::Vector3d d = attitude_h(biased) - attitude_h(x);
  EXPECT_NEAR(d(0), 0.004, 1e-12);
  EXPECT_NEAR(d(1), -0.002, 1e-12);
  EXPECT_NEAR(d(2), 0.0, 1e-12);
}

TEST(EskfJacobian, HeadingModelIsTheTrueYaw) {
  std::mt19937_64 rng(29);
  for (int trial = 0; trial < 20; ++trial) {
    const NominalState x = sample_state(rng);
    const Linearized<1> lin = heading_model(x, heading_h(x) + 0.01, 0.005);
    ASSERT_TRUE(lin.ok);
    EXPECT_NEAR(lin.y(0), 0.01, 1e-12);
    EXPECT_EQ(lin.h(0, err::kBy.offset), 0.0);  // the matcher's yaw is not the AHRS's
    EXPECT_NEAR(lin.r(0, 0), 0.005 * 0.005, 1e-15);
    expect_jacobian<1>(x, Clones{}, lin.h,
                       [](const NominalState& s, const Clones&) {
                         return Eigen::Matrix<double, 1, 1>(heading_h(s) + camera_tilt_yaw_rad(s));
                       },
                       1e-6, "heading");
  }
  NominalState up;
  up.q_body_to_ned = geo::quat_from_euler({0.0, 1.5, 0.0});
  EXPECT_FALSE(heading_model(up, 0.0, 0.01).ok);
  // Banked 30 deg, a camera pitched up 1 deg off its mount is turned 0.5 deg about the vertical, and the
  // perspective of its banked footprint takes half of that back: the matcher's heading reads 0.25 deg more.
  NominalState banked;
  banked.q_body_to_ned = geo::quat_from_euler({30.0 * kDeg, 0.0, 0.0});
  banked.b_cam_tilt_rad = Eigen::Vector2d(0.0, 1.0 * kDeg);
  EXPECT_NEAR(camera_tilt_yaw_rad(banked), 0.25 * kDeg, 1e-9);
  // Against the exact fit, at several banks, headings and tilts; level it reads none of it.
  for (double bank_deg : {0.0, 20.0, 35.0})
    for (double yaw_deg : {0.0, 100.0})
      for (const Eigen::Vector2d& b : {Eigen::Vector2d(0.01, 0.0), Eigen::Vector2d(0.0, 0.01)}) {
        NominalState x;
        x.q_body_to_ned = geo::quat_from_euler({bank_deg * kDeg, 2.0 * kDeg, yaw_deg * kDeg});
        x.b_cam_tilt_rad = b;
        EXPECT_NEAR(fitted_turn_rad(tilted_frame(x, b, 800.0)), camera_tilt_yaw_rad(x), 0.03 * kDeg) << "bank " << bank_deg << " yaw " << yaw_deg;
      }
  banked.q_body_to_ned = Eigen::Quaterniond::Identity();
  EXPECT_NEAR(camera_tilt_yaw_rad(banked), 0.0, 1e-12);
}

TEST(EskfJacobian, HeadingModelSeesTheYawAtExposure) {
  // A frame exposed t_cam after its stamp shows the yaw then: h = yaw + t_cam psi', psi' held.
  std::mt19937_64 rng(37);
  for (int trial = 0; trial < 10; ++trial) {
    NominalState x = sample_state(rng);
    x.t_cam_s = 0.03 * trial;
    const Eigen::Vector3d w = sample_gyro(rng);
    const double rate = yaw_rate_radps(x, w);
    const Linearized<1> lin = heading_model(x, heading_h(x), 0.005, rate);
    ASSERT_TRUE(lin.ok);
    EXPECT_NEAR(lin.h(0, err::kTc.offset), rate, 1e-15);
    expect_jacobian<1>(x, Clones{}, lin.h,
                       [rate](const NominalState& s, const Clones&) {
                         return Eigen::Matrix<double, 1, 1>(heading_h(s) + s.t_cam_s * rate + camera_tilt_yaw_rad(s));
                       },
                       1e-6, "heading at exposure");
    // psi' is the Euler yaw's rate under the body rate w: q(t + dt) = q Exp(w dt).
    const double dt = 1e-6;
    NominalState later = x;
    later.q_body_to_ned = x.q_body_to_ned * geo::quat_exp(w * dt);
    EXPECT_NEAR(geo::wrap_pi(heading_h(later) - heading_h(x)) / dt, rate, 1e-5);
  }
}

TEST(EskfJacobian, NadirFitGainIsWhereASimilarityFitPutsTheNadir) {
  // A camera turned by a small rotation off the attitude its frame is placed with: the exact similarity
  // fit (the test world's, eskf_test_support.hpp) moves the nadir by W L (e_e, -e_n), W = nadir_fit_gain.
  const double lever = 800.0;
  for (double bank_deg : {0.0, 15.0, 30.0, 40.0})
    for (double pitch_deg : {0.0, 4.0})
      for (double yaw_deg : {0.0, 60.0, 135.0})
        for (const Eigen::Vector3d& e_ned : {Eigen::Vector3d(0.005, 0.0, 0.0), Eigen::Vector3d(0.0, 0.005, 0.0),
                                             Eigen::Vector3d(0.003, -0.004, 0.01)}) {
          NominalState x;
          x.q_body_to_ned = geo::quat_from_euler({bank_deg * kDeg, pitch_deg * kDeg, yaw_deg * kDeg});
          PlacedFrame f;
          f.q_placed = x.q_body_to_ned;
          f.q_cam = geo::quat_exp(e_ned) * x.q_body_to_ned;
          f.height_m = lever;
          const Eigen::Vector2d exact = fitted_nadir_ne(f);
          const Eigen::Vector2d model = nadir_fit_gain(x, lever) * lever * Eigen::Vector2d(e_ned.y(), -e_ned.x());
          // The points' spread (+-0.3 L) adds 4-6 % (a variance term the model leaves out); the level
          // model would be off by up to 36 %.
          EXPECT_LT((exact - model).norm(), 0.07 * model.norm() + 0.02)
              << "bank " << bank_deg << " pitch " << pitch_deg << " yaw " << yaw_deg << ": exact " << exact.transpose()
              << ", model " << model.transpose();
        }
  // The hand case: banked 30 deg, the fit sees a roll error across the wing at 1 - tan^2/2 = 0.833 of the
  // level shift, a pitch error along the track at 1 + tan^2/2 = 1.167 (not 1/cos^2 = 1.33, the line of
  // sight's own sensitivity).
  NominalState bank;
  bank.q_body_to_ned = geo::quat_from_euler({30.0 * kDeg, 0.0, 0.0});
  const Eigen::Matrix2d w = nadir_fit_gain(bank, lever);
  EXPECT_NEAR(w(1, 1), 1.0 - std::pow(std::tan(30.0 * kDeg), 2) / 2.0, 1e-9);
  EXPECT_NEAR(w(1, 1), 0.8333, 1e-4);
  EXPECT_NEAR(w(0, 0), 1.1667, 1e-4);
  EXPECT_NEAR(w(0, 1), 0.0, 1e-12);
  EXPECT_TRUE(nadir_fit_gain(NominalState{}, lever).isApprox(Eigen::Matrix2d::Identity()));
  EXPECT_TRUE(nadir_fit_gain(bank, 0.0).isApprox(Eigen::Matrix2d::Identity()));
}

TEST(EskfJacobian, PointingRateIsHowFastTheFoundNadirMoves) {
  // c: a frame exposed dt after its stamp but placed with the stamp's attitude shows its nadir dt c off
  // (the aircraft held still): against the exact fit.
  std::mt19937_64 rng(41);
  for (int trial = 0; trial < 10; ++trial) {
    NominalState x = sample_state(rng);
    const Eigen::Vector3d w = sample_gyro(rng);
    const double dt = 0.002;
    x.t_cam_s = dt;  // c is taken over the middle of the offset
    PlacedFrame f;
    f.q_placed = x.q_body_to_ned;
    f.q_cam = x.q_body_to_ned * geo::quat_exp(w * dt);
    f.height_m = 800.0;
    const Eigen::Vector2d exact = fitted_nadir_ne(f) / dt;
    const Eigen::Vector2d c = camera_pointing_rate_ne(x, w, 800.0);
    EXPECT_LT((c - exact).norm(), 0.04 * exact.norm() + 0.05) << "c " << c.transpose() << ", exact " << exact.transpose();
  }
  // The hand cases at 800 m. Flying north in a coordinated right turn, banked 30 deg, yaw rate 0.189 rad/s
  // (30 m/s): the line of sight's ground point swings forward at L tan(30 deg) psi' = 87 m/s, but that is a
  // turn about the nadir, which the matcher's and VO's fits take up: the nadir they find does not move.
  NominalState turn;
  const double bank = std::numbers::pi / 6, psi_dot = 9.81 * std::tan(bank) / 30.0;
  turn.q_body_to_ned = geo::quat_from_euler({bank, 0.0, 0.0});
  const Eigen::Vector3d w_body = turn.q_body_to_ned.conjugate() * Eigen::Vector3d(0.0, 0.0, psi_dot);
  EXPECT_LT(camera_pointing_rate_ne(turn, w_body, 800.0).norm(), 1e-9);
  EXPECT_NEAR(yaw_rate_radps(turn, w_body), psi_dot, 1e-12);
  // Rolling right at 0.2 rad/s, level: the camera swings left, the nadir found moves 800 x 0.2 = 160 m/s west...
  const Eigen::Vector2d level = camera_pointing_rate_ne(NominalState{}, Eigen::Vector3d(0.2, 0.0, 0.0), 800.0);
  EXPECT_NEAR(level.x(), 0.0, 1e-9);
  EXPECT_NEAR(level.y(), -160.0, 1e-9);
  // ...and banked 30 deg, 0.833 of that (nadir_fit_gain across the wing): 133 m/s.
  const Eigen::Vector2d banked = camera_pointing_rate_ne(turn, Eigen::Vector3d(0.2, 0.0, 0.0), 800.0);
  EXPECT_NEAR(banked.y(), -133.33, 0.01);
  EXPECT_NEAR(banked.x(), 0.0, 1e-9);
  // No lever, no ground to look at.
  EXPECT_TRUE(camera_pointing_rate_ne(turn, w_body, 0.0).isZero());
}

TEST(EskfJacobian, AttitudeInnovationWrapsAcrossPi) {
  NominalState x;
  x.q_body_to_ned = geo::quat_from_euler({0.0, 0.0, 3.13});
  const Linearized<3> lin = attitude_model(x, {0.0, 0.0, -3.13}, Eigen::Vector3d::Ones());
  EXPECT_NEAR(lin.y(2), 2.0 * std::numbers::pi - 6.26, 1e-9);
}

TEST(EskfJacobian, AltitudeModelWithTangentPlaneCurvature) {
  std::mt19937_64 rng(9);
  for (int trial = 0; trial < 10; ++trial) {
    const NominalState x = sample_state(rng);
    const Linearized<1> lin = altitude_model(x, 900.0, 500.0, 1.0);
    expect_jacobian<1>(x, Clones{}, lin.h,
                       [](const NominalState& s, const Clones&) {
                         return Eigen::Matrix<double, 1, 1>(altitude_h(s, 500.0));
                       },
                       1e-6, "altitude");
  }
  // The curvature term is the one the exact local frame has: a point at the origin's altitude
  // 5 km away lies about 2 m below the tangent plane, and still reads as the origin's altitude.
  const geo::LocalFrame frame({46.8, 10.2, 500.0});
  const geo::LatLonAlt far = frame.from_ned({3000.0, 4000.0, 0.0});
  NominalState x;
  x.p_ned_m = frame.to_ned({far.lat_deg, far.lon_deg, 500.0});
  EXPECT_NEAR(x.p_ned_m.z(), 5000.0 * 5000.0 / (2.0 * kEarthRadiusM), 0.1);
  EXPECT_NEAR(altitude_h(x, 500.0), 500.0, 0.02);
}

TEST(EskfJacobian, PositionModelWithTimeOffset) {
  std::mt19937_64 rng(13);
  for (double tau : {0.0, 0.0031, 0.2}) {
    const NominalState x = sample_state(rng);
    const Linearized<2> lin = position_ne_model(x, Eigen::Vector2d(1.0, 2.0), Eigen::Matrix2d::Identity(), tau);
    expect_jacobian<2>(x, Clones{}, lin.h,
                       [tau](const NominalState& s, const Clones&) { return position_ne_h(s, tau); }, 1e-6, "position");
  }
}

TEST(EskfJacobian, SatelliteFixModelWithTheCameraTilt) {
  std::mt19937_64 rng(23);
  std::normal_distribution<double> tilt(0.0, 0.01);
  for (double lever : {300.0, 800.0}) {
    NominalState x = sample_state(rng);
    x.b_cam_tilt_rad = Eigen::Vector2d(tilt(rng), tilt(rng));
    x.t_cam_s = 0.045;
    const Eigen::Vector2d c(30.0, -12.0);  // the line of sight's ground rate, held
    const double tau = 0.0031;
    const Linearized<2> lin =
        position_ne_model(x, Eigen::Vector2d(1.0, 2.0), Eigen::Matrix2d::Identity(), tau, CameraPointing{lever}, c);
    expect_jacobian<2>(
        x, Clones{}, lin.h,
        [tau, lever, c, gain = nadir_fit_gain(x, lever)](const NominalState& s, const Clones&) {
          // W held at the nominal, as c is (its change with the attitude is second order).
          return Eigen::Vector2d(position_ne_h(s, tau) + camera_tilt_shift_ne(s, lever, gain) +
                                 s.t_cam_s * (s.v_ned_mps.head<2>() + c));
        },
        1e-6, "satellite fix with camera tilt and time offset");
  }
  // The hand case: flying east (yaw 90 deg), the camera pitched up 1 deg at 500 m sees 8.73 m ahead, east.
  NominalState east;
  east.q_body_to_ned = geo::quat_from_euler({0.0, 0.0, std::numbers::pi / 2});
  east.b_cam_tilt_rad = Eigen::Vector2d(0.0, 1.0 * std::numbers::pi / 180.0);
  const Eigen::Vector2d s = camera_tilt_shift_ne(east, 500.0);
  EXPECT_NEAR(s.x(), 0.0, 1e-9);
  EXPECT_NEAR(s.y(), 8.727, 0.001);
  // ...and rolled right 1 deg, it looks left: north when flying east.
  east.b_cam_tilt_rad = Eigen::Vector2d(1.0 * std::numbers::pi / 180.0, 0.0);
  EXPECT_NEAR(camera_tilt_shift_ne(east, 500.0).x(), 8.727, 0.001);
  // Banked 30 deg flying north: the pitch tilt turns with the wings, 8.727 cos 30 = 7.557 m, and the fit
  // sees it along the track at 1 + tan^2(30)/2: 8.817 m north; a roll tilt across it at 1 - tan^2(30)/2:
  // 8.727 x 0.833 = 7.272 m west.
  NominalState banked;
  banked.q_body_to_ned = geo::quat_from_euler({30.0 * kDeg, 0.0, 0.0});
  banked.b_cam_tilt_rad = Eigen::Vector2d(0.0, 1.0 * kDeg);
  EXPECT_NEAR(camera_tilt_shift_ne(banked, 500.0).x(), 8.817, 0.001);
  EXPECT_NEAR(camera_tilt_shift_ne(banked, 500.0).y(), 0.0, 1e-9);
  banked.b_cam_tilt_rad = Eigen::Vector2d(1.0 * kDeg, 0.0);
  EXPECT_NEAR(camera_tilt_shift_ne(banked, 500.0).y(), -7.272, 0.001);
}

TEST(EskfJacobian, CameraTiltShiftIsWhatTheFitSees) {
  // The camera tilted off its mount by b: the exact similarity fit of a frame placed without it
  // (eskf_test_support.hpp) against camera_tilt_shift_ne, banked, pitched and at several headings.
  for (double bank_deg : {0.0, 20.0, 35.0})
    for (double yaw_deg : {0.0, 70.0, 200.0})
      for (const Eigen::Vector2d& b : {Eigen::Vector2d(0.01, 0.0), Eigen::Vector2d(0.0, 0.01), Eigen::Vector2d(-0.006, 0.008)}) {
        NominalState x;
        x.q_body_to_ned = geo::quat_from_euler({bank_deg * kDeg, 3.0 * kDeg, yaw_deg * kDeg});
        x.b_cam_tilt_rad = b;
        const Eigen::Vector2d exact = fitted_nadir_ne(tilted_frame(x, b, 600.0)), model = camera_tilt_shift_ne(x, 600.0);
        EXPECT_LT((exact - model).norm(), 0.07 * model.norm() + 0.02)
            << "bank " << bank_deg << " yaw " << yaw_deg << ": exact " << exact.transpose() << ", model " << model.transpose();
      }
}

TEST(EskfJacobian, SatelliteFixPlacedWithTheFiltersTilt) {
  // A frame placed with the filter's roll/pitch moves with the filter's tilt error: the measurement
  // of a true state s taken with the nominal x is p(s) + camera shift(s) + L (dtheta_e, -dtheta_n),
  // dtheta = s (-) x (global error).
  std::mt19937_64 rng(31);
  std::normal_distribution<double> tilt(0.0, 0.01);
  for (double lever : {300.0, 800.0}) {
    NominalState x = sample_state(rng);
    x.b_cam_tilt_rad = Eigen::Vector2d(tilt(rng), tilt(rng));
    const double tau = 0.0031;
    const Linearized<2> lin =
        position_ne_model(x, Eigen::Vector2d(1.0, 2.0), Eigen::Matrix2d::Identity(), tau, CameraPointing{lever, true});
    expect_jacobian<2>(
        x, Clones{}, lin.h,
        [tau, lever, x, gain = nadir_fit_gain(x, lever)](const NominalState& s, const Clones&) {
          const Eigen::Vector3d d = difference(s, x).segment<3>(err::kTheta.offset);
          return Eigen::Vector2d(position_ne_h(s, tau) + camera_tilt_shift_ne(s, lever, gain) +
                                 gain * lever * Eigen::Vector2d(d.y(), -d.x()) + s.t_cam_s * s.v_ned_mps.head<2>());
        },
        1e-6, "satellite fix with the filter's tilt");
    // Without the filter's tilt the fix does not see dtheta's north and east components.
    const Linearized<2> own =
        position_ne_model(x, Eigen::Vector2d(1.0, 2.0), Eigen::Matrix2d::Identity(), tau, CameraPointing{lever, false});
    EXPECT_NEAR((lin.h.block<2, 2>(0, err::kTheta.offset) - own.h.block<2, 2>(0, err::kTheta.offset)).norm(),
                lever * nadir_fit_gain(x, lever).norm(), 1e-9);
  }
  // The hand case: flying north level, the aircraft truly rolled 1 deg further right than the filter
  // believes; its camera looks 1 deg left, so at 500 m the fix lands 8.73 m west.
  NominalState north;
  const Linearized<2> lin = position_ne_model(north, Eigen::Vector2d::Zero(), Eigen::Matrix2d::Identity(), 0.0,
                                              CameraPointing{500.0, true});
  ErrVector dx = ErrVector::Zero();
  dx(err::kTheta.offset) = 1.0 * std::numbers::pi / 180.0;  // about north: right wing down
  const Eigen::Vector2d moved = lin.h.leftCols<err::kSize>() * dx;
  EXPECT_NEAR(moved.x(), 0.0, 1e-9);
  EXPECT_NEAR(moved.y(), -8.727, 0.001);
}

TEST(EskfJacobian, VoDisplacementModelIncludingTheClone) {
  std::mt19937_64 rng(17);
  for (int slot = 0; slot < kMaxClones; ++slot) {
    const NominalState x = sample_state(rng);
    Clones clones{};
    for (int k = 0; k < kMaxClones; ++k) {
      clones[k].active = true;
      clones[k].t_s = k;
      clones[k].p_ne_m = Eigen::Vector2d(10.0 * k, -5.0 * k);
    }
    const double tau = 0.004, used = 0.02 * slot - 0.03;  // the heading bias the caller corrected
    const Linearized<2> lin =
        vo_displacement_model(x, clones, slot, Eigen::Vector2d(8.0, 1.0), Eigen::Matrix2d::Identity(), tau, used);
    ASSERT_TRUE(lin.ok);
    expect_jacobian<2>(
        x, clones, lin.h,
        [slot, tau, used](const NominalState& s, const Clones& c) { return vo_displacement_h(s, c, slot, tau, used); },
        1e-6, "vo");
    // The heading bias and the scale are both seen (cross- and along-track of the displacement).
    EXPECT_GT((lin.h.block<2, 1>(0, err::kBy.offset).norm()), 100.0);
    EXPECT_GT((lin.h.block<2, 1>(0, err::kK.offset).norm()), 100.0);
  }
  Clones none{};
  EXPECT_FALSE(
      vo_displacement_model(NominalState{}, none, 0, Eigen::Vector2d::Zero(), Eigen::Matrix2d::Identity(), 0, 0).ok);
}

TEST(EskfJacobian, VoDisplacementModelWithTheCameraTiltInATurn) {
  // The clone's frame was 0.3 rad of turn ago and 12 m lower; h adds (G1 - G0) b to the displacement
  // the frames see, with the turn held fixed (a yaw error is common to both frames).
  std::mt19937_64 rng(29);
  std::normal_distribution<double> tilt(0.0, 0.01);
  for (double lever : {300.0, 800.0}) {
    NominalState x = sample_state(rng);
    x.b_cam_tilt_rad = Eigen::Vector2d(tilt(rng), tilt(rng));
    Clones clones{};
    clones[1].active = true;
    clones[1].t_s = 1.0;
    clones[1].p_ne_m = Eigen::Vector2d(-20.0, 15.0);
    clones[1].camera_lever_m = lever - 12.0;
    NominalState at_clone = x;  // the clone's frame: 0.3 rad of heading earlier, less banked
    const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
    at_clone.q_body_to_ned = geo::quat_from_euler({0.5 * e.roll, e.pitch, e.yaw - 0.3});
    clones[1].tilt_jacobian_body = vo_clone_tilt_jacobian(at_clone, lever - 12.0);
    const VoCameraGeometry told{lever, 0.3, Eigen::Vector2d::Zero(), 0.0, nadir_fit_gain(x, lever),
                                vo_clone_nadir_gain(x, lever, lever - 12.0, position_ne_h(x, 0.004) - clones[1].p_ne_m),
                                camera_tilt_yaw_row(x)};
    const double tau = 0.004, used = -0.01;
    const Linearized<2> lin = vo_displacement_model(x, clones, 1, Eigen::Vector2d(8.0, 1.0), Eigen::Matrix2d::Identity(),
                                                    tau, used, told);
    ASSERT_TRUE(lin.ok);
    expect_jacobian<2>(
        x, clones, lin.h,
        [tau, used, told](const NominalState& s, const Clones& c) { return vo_displacement_h(s, c, 1, tau, used, told); },
        1e-6, "vo with camera tilt");
    EXPECT_GT((lin.h.block<2, 2>(0, err::kCt.offset).norm()), 0.1 * lever);
    // Without a lever at t1, or a clone made without one, the tilt is not in the model.
    const Linearized<2> blind = vo_displacement_model(x, clones, 1, Eigen::Vector2d(8.0, 1.0),
                                                      Eigen::Matrix2d::Identity(), tau, used, {0.0, 0.3});
    EXPECT_TRUE((blind.h.block<2, 2>(0, err::kCt.offset).isZero()));
    clones[1].camera_lever_m = 0.0;
    const Linearized<2> no_clone_lever = vo_displacement_model(x, clones, 1, Eigen::Vector2d(8.0, 1.0),
                                                               Eigen::Matrix2d::Identity(), tau, used, told);
    EXPECT_TRUE((no_clone_lever.h.block<2, 2>(0, err::kCt.offset).isZero()));
  }
  // The hand case: a camera pitched up 1 deg at 500 m sees 8.73 m ahead. From flying north to flying
  // east (a 90 deg turn) what it sees moves from 8.73 m north to 8.73 m east of the aircraft, so VO
  // sees the aircraft move 8.73 m east and 8.73 m south more than it did.
  NominalState east;
  east.q_body_to_ned = geo::quat_from_euler({0.0, 0.0, std::numbers::pi / 2});
  east.b_cam_tilt_rad = Eigen::Vector2d(0.0, 1.0 * std::numbers::pi / 180.0);
  Clones c{};
  c[0].active = true;
  c[0].camera_lever_m = 500.0;
  NominalState north = east;
  north.q_body_to_ned = Eigen::Quaterniond::Identity();
  c[0].tilt_jacobian_body = vo_clone_tilt_jacobian(north, 500.0);
  const Eigen::Vector2d seen = vo_displacement_h(east, c, 0, 0.0, 0.0, {500.0, std::numbers::pi / 2});
  EXPECT_NEAR(seen.x(), -8.727, 0.001);
  EXPECT_NEAR(seen.y(), 8.727, 0.001);
  // In a straight line (no turn, same height) the shift cancels.
  EXPECT_NEAR(vo_displacement_h(east, c, 0, 0.0, 0.0, {500.0, 0.0}).norm(), 0.0, 1e-9);
}

TEST(EskfJacobian, VoDisplacementModelWithTheCameraTimeOffset) {
  // Each end shows the ground t_cam after its stamp: (I - t_cam psi' rot90) D + t_cam (v + c1 - g0), g0 the
  // clone's (held).
  std::mt19937_64 rng(43);
  for (double t_cam : {0.0, 0.06}) {
    NominalState x = sample_state(rng);
    x.t_cam_s = t_cam;
    Clones clones{};
    clones[2].active = true;
    clones[2].t_s = 1.0;
    clones[2].p_ne_m = Eigen::Vector2d(-20.0, 15.0);
    clones[2].seen_ground_rate_ne_mps = Eigen::Vector2d(25.0, 40.0);
    const VoCameraGeometry camera{0.0, 0.2, Eigen::Vector2d(-8.0, 30.0), 0.15};
    const double tau = 0.004, used = 0.01;
    const Linearized<2> lin = vo_displacement_model(x, clones, 2, Eigen::Vector2d(8.0, 1.0),
                                                    Eigen::Matrix2d::Identity(), tau, used, camera);
    ASSERT_TRUE(lin.ok);
    expect_jacobian<2>(
        x, clones, lin.h,
        [tau, used, camera](const NominalState& s, const Clones& c) {
          return vo_displacement_h(s, c, 2, tau, used, camera);
        },
        1e-6, "vo with camera time offset");
    const Eigen::Vector2d change = x.v_ned_mps.head<2>() + camera.pointing_rate1_ne_mps - clones[2].seen_ground_rate_ne_mps;
    const Eigen::Vector2d d = position_ne_h(x, tau) - clones[2].p_ne_m;
    const Eigen::Vector2d turned = change - 0.15 * Eigen::Vector2d(-d.y(), d.x());  // the late yaw's rotation
    EXPECT_NEAR((lin.h.block<2, 1>(0, err::kTc.offset).norm()), x.k_vo * turned.norm(), 1e-9);
  }
  // On a straight leg the seen ground moves alike at both ends and the offset cancels.
  NominalState x;
  x.v_ned_mps = Eigen::Vector3d(30.0, 5.0, 0.0);
  x.t_cam_s = 0.05;
  Clones c{};
  c[0].active = true;
  c[0].seen_ground_rate_ne_mps = x.v_ned_mps.head<2>();
  NominalState on_time = x;
  on_time.t_cam_s = 0.0;
  EXPECT_NEAR((vo_displacement_h(x, c, 0, 0.0, 0.0) - vo_displacement_h(on_time, c, 0, 0.0, 0.0)).norm(), 0.0, 1e-12);
}

TEST(EskfJacobian, CloneCreation) {
  std::mt19937_64 rng(19);
  const NominalState x = sample_state(rng);
  const double tau = 0.0025;
  expect_jacobian<2>(x, Clones{}, clone_jacobian(tau),
                     [tau](const NominalState& s, const Clones&) { return position_ne_h(s, tau); }, 1e-6, "clone");
}

TEST(EskfState, InjectAndDifferenceAreInverse) {
  std::mt19937_64 rng(23);
  std::normal_distribution<double> n(0.0, 0.1);
  for (int trial = 0; trial < 20; ++trial) {
    const NominalState x = sample_state(rng);
    ErrVector d;
    for (int i = 0; i < err::kSize; ++i) d(i) = n(rng);
    EXPECT_LT((difference(inject(x, d), x) - d).norm(), 1e-12);
    const NominalState y = from_vector(to_vector(x));
    EXPECT_LT(difference(y, x).norm(), 1e-15);
  }
}

TEST(EskfState, LeftJacobianOfSo3) {
  const Eigen::Vector3d phi(0.3, -0.2, 0.5), d(1e-6, -2e-6, 1.5e-6);
  const Eigen::Quaterniond lhs = geo::quat_exp(phi + d);
  const Eigen::Quaterniond rhs = geo::quat_exp(so3_left_jacobian(phi) * d) * geo::quat_exp(phi);
  EXPECT_LT(geo::quat_log(lhs * rhs.conjugate()).norm(), 1e-11);
  EXPECT_LT((so3_left_jacobian(Eigen::Vector3d(1e-8, 0, 0)) - Eigen::Matrix3d::Identity()).norm(), 1e-8);
}

TEST(ChiSquare, KnownQuantiles) {
  EXPECT_NEAR(chi2_quantile(1, 0.95), 3.841458820694124, 1e-9);
  EXPECT_NEAR(chi2_quantile(2, 0.999), 13.815510557964274, 1e-9);
  EXPECT_NEAR(chi2_quantile(3, 0.9999), 21.10751347, 1e-6);
  EXPECT_NEAR(chi2_quantile(750, 0.025), 676.0, 1.0);
  EXPECT_NEAR(chi2_cdf(2, -2.0 * std::log(0.05)), 0.95, 1e-12);
  EXPECT_TRUE(std::isnan(chi2_quantile(0, 0.5)));
}
