// ESKF integrity: chi-square gating of false satellite fixes, re-anchoring after a disconnected
// segment and after consistent rejections (bounded), adaptive noise, operator hints, a positive
// definite covariance under stress, and bad input counted and dropped.
#include <gtest/gtest.h>

#include <cstdio>
#include <set>

#include "eskf_test_support.hpp"
#include "estimation/chi_square.hpp"

using namespace eskf_test;

TEST(EskfIntegrity, FalseFixesAreRejectedTrueFixesAccepted) {
  // GIVEN satellite-anchored flights (VO + a fix about every 0.6 s, 400 ms late, sigma 5 m) where
  // every other fix is a wrong match 50-500 m off that claims the same 5 m accuracy
  int false_total = 0, false_rejected = 0, true_total = 0, true_accepted = 0, reanchors = 0;
  const std::vector<Profile> profiles = {mixed(120.0), straight(120.0, 80.0)};
  for (size_t pi = 0; pi < profiles.size(); ++pi) {
    const Flight f = generate(profiles[pi]);
    for (uint64_t seed = 1; seed <= 5; ++seed) {
      FilterRun fr(f, seed * 77 + pi);
      Eskf& filter = fr.filter;
      std::set<double> false_times;
      std::mt19937_64 bad(seed);
      std::uniform_real_distribution<double> dist(50.0, 500.0), dir(0.0, 2.0 * std::numbers::pi);
      int n = 0;
      RunOptions o;
      o.vo_sigma_m = 0.5;
      o.sat_every_s = 0.5;
      o.sat_delay_s = 0.4;
      o.sat_hook = [&](double t, Eigen::Vector2d& z, Eigen::Matrix2d&) {
        if (n++ % 2 == 1) {
          const double d = dist(bad), a = dir(bad);
          z += d * Eigen::Vector2d(std::cos(a), std::sin(a));
          false_times.insert(t);
        }
        return true;
      };
      o.sat_outcome = [&](double t, FusionOutcome out) {
        const bool is_false = false_times.count(t) > 0;
        if (is_false) {
          ++false_total;
          false_rejected += out == FusionOutcome::kRejectedGate;
        } else {
          ++true_total;
          true_accepted += out == FusionOutcome::kFused;
        }
      };
      // WHEN they are flown
      fr(o);
      reanchors += filter.reanchors();
    }
  }
  const double rej = 100.0 * false_rejected / false_total, acc = 100.0 * true_accepted / true_total;
  std::printf("false fixes rejected %d/%d (%.2f %%), true fixes accepted %d/%d (%.2f %%), re-anchors %d\n",
              false_rejected, false_total, rej, true_accepted, true_total, acc, reanchors);
  // THEN >= 99 % of the false fixes are rejected and >= 99 % of the true ones accepted
  EXPECT_GE(rej, 99.0);
  EXPECT_GE(acc, 99.0);
  EXPECT_GT(false_total, 500);
  // ...and random wrong matches never look consistent enough to re-anchor on
  EXPECT_EQ(reanchors, 0);
}

TEST(EskfIntegrity, RejectedFixIsCountedAndReported) {
  const Flight f = generate(straight(30.0));
  FilterRun fr(f, 1);
  Eskf& filter = fr.filter;
  RunOptions o;
  o.vo_sigma_m = 0.5;
  o.sat_every_s = 1.0;
  o.sat_delay_s = 0.3;
  o.sat_hook = [](double t, Eigen::Vector2d& z, Eigen::Matrix2d&) {
    if (std::abs(t - 20.0) < 0.01) z += Eigen::Vector2d(120.0, -40.0);
    return true;
  };
  fr(o);
  EXPECT_EQ(filter.aid(AidKind::kSatellite).n_rejected_gate, 1u);
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  const auto it = std::find_if(events.begin(), events.end(),
                               [](const FilterEvent& e) { return e.type == EventType::kFixRejected; });
  ASSERT_NE(it, events.end());
  EXPECT_NEAR(it->t_s, 20.0, 0.01);
  EXPECT_GT(it->value, 1.0);  // the test ratio
}

TEST(EskfIntegrity, ReanchorsAfterADisconnectedSegment) {
  // GIVEN 100 s of IMU-only flight (sigma_h of hundreds of metres)
  const Flight f = generate(mixed(140.0));
  FilterRun fr(f, 2024);
  Eskf& filter = fr.filter;
  RunOptions o;
  o.sat_every_s = 1.0;
  o.sat_delay_s = 0.5;
  o.sat_start_s = 100.0;
  o.vo_sigma_m = 0.0;
  const RunResult r = fr(o);
  // WHEN precise fixes return after the gap
  const size_t gap_end = 99;  // evaluation at t = 100 s
  const double err_before = r.horiz_error_m[gap_end], sigma_before = r.outputs[gap_end].sigma_h_m;
  // THEN the first fix, far off but small against the filter's P, is accepted: a position reset
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  const auto reset = std::find_if(events.begin(), events.end(), [](const FilterEvent& e) {
    return e.type == EventType::kPositionReset && e.t_s >= 100.0;
  });
  ASSERT_NE(reset, events.end());
  std::printf("disconnected segment: error %.0f m (sigma_h %.0f m) before, reset of %.0f m, error %.1f m 10 s later\n",
              err_before, sigma_before, reset->value, r.horiz_error_m[110]);
  // How far 100 s of IMU alone drifts depends on the drawn IMU errors and on the platform's floating
  // point (this seed: 55 m on x86-64, 37 m on aarch64, where GCC contracts to FMA): tens of metres.
  EXPECT_GT(err_before, 30.0);
  EXPECT_GT(err_before, 10.0 * r.horiz_error_m[110]);
  EXPECT_LT(reset->t_s, 101.5);
  EXPECT_LT(r.horiz_error_m[110], 15.0);
  // ...and the filter is consistent again (position NEES inside the 99.9 % quantile)
  for (size_t k = 105; k < r.epochs.size(); ++k) EXPECT_LT(nees(r.epochs[k], 0, 3), chi2_quantile(3, 0.999)) << k;
  EXPECT_EQ(filter.reanchors(), 0);
}

TEST(EskfIntegrity, ConfidentFilterReanchorsOnConsistentRejectedFixesBounded) {
  // GIVEN an anchored filter; from 40 s on every fix is 150 m away from where the filter is sure
  // it is (as if the filter had been dragged off), and again from 60 s by another 120 m
  const Flight f = generate(mixed(120.0));
  FilterRun fr(f, 8);
  Eskf& filter = fr.filter;
  std::vector<std::pair<double, FusionOutcome>> outcomes;
  RunOptions o;
  o.vo_sigma_m = 0.5;
  o.sat_every_s = 1.0;
  o.sat_delay_s = 0.4;
  o.sat_hook = [](double t, Eigen::Vector2d& z, Eigen::Matrix2d&) {
    if (t >= 40.0) z += Eigen::Vector2d(150.0, -20.0);
    if (t >= 60.0) z += Eigen::Vector2d(0.0, 120.0);
    return true;
  };
  o.sat_outcome = [&](double t, FusionOutcome out) { outcomes.emplace_back(t, out); };
  fr(o);
  // THEN it rejects the first few, re-anchors on the consistent ones, then fuses them again...
  std::vector<double> resets;
  for (const auto& [t, out] : outcomes) {
    if (out == FusionOutcome::kReset) resets.push_back(t);
  }
  ASSERT_EQ(resets.size(), 2u);
  std::printf("consistent offsets at 40 s and 60 s: re-anchored at %.1f s and %.1f s (min interval %.0f s)\n",
              resets[0], resets[1], fr.cfg.integrity.reanchor_min_interval_s);
  EXPECT_GE(resets[0], 42.0);
  EXPECT_LT(resets[0], 44.5);
  int fused_after = 0;
  for (const auto& [t, out] : outcomes) fused_after += t > resets[0] + 0.5 && t < 60.0 && out == FusionOutcome::kFused;
  EXPECT_GE(fused_after, 14);
  // ...and the second offset only after the minimum interval (bounded policy)
  EXPECT_GE(resets[1], resets[0] + fr.cfg.integrity.reanchor_min_interval_s);
  EXPECT_EQ(filter.reanchors(), 2);
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  EXPECT_EQ(std::count_if(events.begin(), events.end(), [](const FilterEvent& e) { return e.type == EventType::kReanchor; }),
            2);
}

TEST(EskfIntegrity, AdaptiveNoiseInflatesForUnderstatedFixesAndStaysForHonestOnes) {
  const Flight f = generate(mixed(150.0));
  for (const double true_sigma : {5.0, 12.0}) {
    FilterRun fr(f, 31);
    Eskf& filter = fr.filter;
    std::mt19937_64 extra(5);
    std::normal_distribution<double> n(0.0, std::sqrt(true_sigma * true_sigma - 25.0));
    RunOptions o;
    o.vo_sigma_m = 0.5;
    o.sat_every_s = 1.0;
    o.sat_delay_s = 0.4;
    o.sat_sigma_m = 5.0;  // what the fix claims
    o.sat_hook = [&](double, Eigen::Vector2d& z, Eigen::Matrix2d&) {
      z += Eigen::Vector2d(n(extra), n(extra));  // what it really has
      return true;
    };
    const RunResult r = fr(o);
    const double scale = filter.aid(AidKind::kSatellite).noise_scale;
    int inside = 0;
    for (size_t k = 60; k < r.epochs.size(); ++k) inside += nees(r.epochs[k], 0, 2) <= chi2_quantile(2, 0.99);
    std::printf("fixes claiming 5 m with %.0f m real: noise scale %.2f, late epochs with position NEES inside 99 %%: "
                "%d/%zu, rejected %u\n",
                true_sigma, scale, inside, r.epochs.size() - 60, filter.aid(AidKind::kSatellite).n_rejected_gate);
    if (true_sigma == 5.0) {
      EXPECT_LE(scale, 1.5);
    } else {
      EXPECT_GE(scale, 3.0);
      EXPECT_LE(scale, fr.cfg.sat.aid.adaptive_max_scale);
    }
    EXPECT_GE(inside, 0.9 * static_cast<double>(r.epochs.size() - 60));
  }
}

TEST(EskfIntegrity, OperatorHintGivesManualAndOverridesALostFilter) {
  const Flight f = generate(straight(90.0));
  FilterRun fr(f, 4);
  Eskf& filter = fr.filter;
  RunOptions o;
  fr(o);  // IMU only: lost
  ASSERT_TRUE(filter.frame());
  const double t = filter.time_s();
  // GIVEN a lost filter, WHEN the operator sends a hint 3 km away (sigma 200 m)
  const Eigen::Vector3d p = filter.state().p_ned_m + Eigen::Vector3d(2000.0, 2200.0, 0.0);
  const geo::LatLonAlt ll = filter.frame()->from_ned(p);
  const FusionOutcome out = filter.fuse_hint(t, {ll.lat_deg, ll.lon_deg}, 200.0);
  // THEN it replaces the position (no satellite fix for > 30 s) and the output says MANUAL
  EXPECT_EQ(out, FusionOutcome::kReset);
  EXPECT_LT((filter.state().p_ned_m - p).head<2>().norm(), 1.0);
  const GpsOutputSnapshot g = filter.output();
  EXPECT_EQ(g.confidence, Confidence::kManual);
  EXPECT_EQ(g.fix_type, 3);
  EXPECT_EQ(g.satellites_visible, 6);
  EXPECT_NEAR(g.horiz_accuracy_m, 200.0, 1.0);
  EXPECT_STREQ(g.source, "hint");
}

TEST(EskfIntegrity, HintFarFromAnAnchoredFilterIsRejected) {
  const Flight f = generate(straight(40.0));
  FilterRun fr(f, 6);
  Eskf& filter = fr.filter;
  RunOptions o;
  o.sat_every_s = 1.0;
  o.vo_sigma_m = 0.5;
  fr(o);
  const geo::LatLonAlt ll = filter.frame()->from_ned(filter.state().p_ned_m + Eigen::Vector3d(3000.0, 0.0, 0.0));
  EXPECT_EQ(filter.fuse_hint(filter.time_s(), {ll.lat_deg, ll.lon_deg}, 200.0), FusionOutcome::kRejectedGate);
  // A hint near the filter's own position is fused (and makes little difference).
  const geo::LatLonAlt near = filter.frame()->from_ned(filter.state().p_ned_m + Eigen::Vector3d(50.0, 0.0, 0.0));
  EXPECT_EQ(filter.fuse_hint(filter.time_s(), {near.lat_deg, near.lon_deg}, 200.0), FusionOutcome::kFused);
}

TEST(EskfIntegrity, CovarianceStaysSymmetricPositiveDefinite) {
  // GIVEN a long flight with very precise VO (1 cm) and fixes (0.5 m) that stress the update
  const Flight f = generate(mixed(120.0));
  EskfConfig cfg = matched_config();
  cfg.vo.min_sigma_m = 0.01;
  cfg.sat.min_sigma_m = 0.5;
  FilterRun fr(f, 12, cfg);
  Eskf& filter = fr.filter;
  RunOptions o;
  o.vo_sigma_m = 0.01;
  o.sat_every_s = 0.5;
  o.sat_sigma_m = 0.5;
  o.sat_delay_s = 0.7;
  o.eval_every_s = 5.0;
  const RunResult r = fr(o);
  for (const Epoch& e : r.epochs) {
    // THEN P stays exactly symmetric and positive definite
    EXPECT_EQ((e.p - e.p.transpose()).cwiseAbs().maxCoeff(), 0.0);
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<ErrCov>(e.p).eigenvalues().minCoeff(), 0.0);
  }
  const AugCov& p = filter.augmented_covariance();
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<AugCov>(p).eigenvalues().minCoeff(), -1e-9);
  EXPECT_EQ(filter.covariance_repairs(), 0);
}

TEST(EskfIntegrity, BadInputIsCountedAndDroppedNeverFatal) {
  const Flight f = generate(straight(10.0));
  Eskf filter(matched_config());
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  // Before initialisation: nothing crashes, nothing is valid.
  EXPECT_FALSE(filter.on_imu(0.0, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()));
  EXPECT_EQ(filter.fuse_altitude(0.0, 500.0), FusionOutcome::kRejectedInvalid);
  EXPECT_FALSE(filter.output().valid);
  InitialFix bad;
  bad.position = {nan, 10.0, 0.0};
  filter.initialize(bad);
  EXPECT_FALSE(filter.initialized());
  InitialFix fix;
  fix.position = {46.8, 10.2, 500.0};
  fix.v_ned_mps = f.truth.front().v_ned_mps;
  filter.initialize(fix);
  filter.fuse_attitude(0.0, geo::euler_from_quat(f.truth.front().q));
  size_t k = 0;
  for (; k < 200; ++k) filter.on_imu(f.imu[k].t_s, f.imu[k].gyro_radps, f.imu[k].accel_mps2);
  EXPECT_FALSE(filter.on_imu(nan, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()));
  EXPECT_FALSE(filter.on_imu(f.imu[k].t_s, Eigen::Vector3d(nan, 0, 0), Eigen::Vector3d::Zero()));
  EXPECT_FALSE(filter.on_imu(f.imu[k].t_s, Eigen::Vector3d::Zero(), Eigen::Vector3d(0, inf, 0)));
  EXPECT_FALSE(filter.on_imu(f.imu[k - 5].t_s, f.imu[k].gyro_radps, f.imu[k].accel_mps2));  // backwards
  const double t = filter.time_s();
  EXPECT_EQ(filter.fuse_attitude(t, {nan, 0, 0}), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_altitude(t, inf), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_satellite(t, {95.0, 10.0}, Eigen::Matrix2d::Identity()), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_satellite(t, {46.8, 10.2}, -Eigen::Matrix2d::Identity()), FusionOutcome::kRejectedInvalid);
  Eigen::Matrix2d nan_cov = Eigen::Matrix2d::Identity();
  nan_cov(0, 1) = nan;
  EXPECT_EQ(filter.fuse_position_ne(t, Eigen::Vector2d::Zero(), nan_cov), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_vo(t, t - 1.0, Eigen::Vector2d::Zero(), Eigen::Matrix2d::Identity()),
            FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_hint(nan, {46.8, 10.2}, 200.0), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.mark_frame(inf), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.counters().imu_dropped, 5u);      // incl. one before initialisation
  EXPECT_EQ(filter.counters().inputs_dropped, 10u);  // incl. one before initialisation and the bad fix
  for (; k < f.imu.size(); ++k) filter.on_imu(f.imu[k].t_s, f.imu[k].gyro_radps, f.imu[k].accel_mps2);
  EXPECT_TRUE(to_vector(filter.state()).allFinite());
  EXPECT_TRUE(filter.output().valid);
}

TEST(EskfIntegrity, ImuGapIsBridgedAndWidensTheCovariance) {
  const Flight f = generate(straight(20.0));
  Eskf filter(matched_config());
  start_at_truth(filter, f);
  double sigma_before = 0.0, sigma_after = 0.0;
  for (const Sample& s : f.imu) {
    if (s.t_s > 8.0 && s.t_s < 10.0) continue;  // 2 s without IMU
    const bool first_after = s.t_s >= 10.0 && sigma_before == 0.0;
    if (first_after) sigma_before = filter.output().sigma_h_m;
    filter.on_imu(s.t_s, s.gyro_radps, s.accel_mps2);
    if (first_after) sigma_after = filter.output().sigma_h_m;
  }
  EXPECT_EQ(filter.counters().imu_gaps, 1u);
  EXPECT_GT(sigma_after, sigma_before + 2.0);  // 2 s of unknown acceleration (GapNoise)
  EXPECT_TRUE(to_vector(filter.state()).allFinite());
  EXPECT_LT((filter.state().p_ned_m - f.truth.back().p_ned_m).norm(), 5.0);  // straight: constant velocity is right
}
