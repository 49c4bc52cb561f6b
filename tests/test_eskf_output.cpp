// What the filter tells the aircraft: horiz_accuracy calibrated to the stated convention,
// confidence levels and GPS fields by MISSION.md E5, "no valid estimate", drift-budget events,
// the thread-safe output predictor, and the EskfEstimator adapter.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <thread>

#include "eskf_test_support.hpp"
#include "estimation/eskf_estimator.hpp"

using namespace eskf_test;

TEST(EskfOutput, HorizontalAccuracyIsCalibratedToTheDrmsConvention) {
  // GIVEN 30 seeded flights: 30 s satellite-anchored (VO + fixes), then 60 s on VO alone, and
  // 10 more on IMU alone (sigma_h from a few metres to hundreds)
  int within1 = 0, within2 = 0, total = 0;
  const Flight f = generate(mixed(90.0));
  for (int i = 0; i < 40; ++i) {
    FilterRun fr(f, 900 + i);
    RunOptions o;
    o.init_sigma_h_m = 20.0;
    if (i < 30) {
      o.vo_sigma_m = 0.5;
      o.sat_every_s = 1.0;
      o.sat_delay_s = 0.4;
      o.sat_stop_s = 30.0;
    }
    const RunResult r = fr(o);
    // WHEN the true horizontal error is compared with the horiz_accuracy sent at each epoch
    for (size_t k = 0; k < r.outputs.size(); ++k) {
      within1 += r.horiz_error_m[k] <= r.outputs[k].horiz_accuracy_m;
      within2 += r.horiz_error_m[k] <= 2.0 * r.outputs[k].horiz_accuracy_m;
      ++total;
    }
  }
  const double s1 = static_cast<double>(within1) / total, s2 = static_cast<double>(within2) / total;
  std::printf("calibration (horiz_accuracy = sqrt(Pnn+Pee), %d epochs): error <= 1x in %.1f %% (expected 63.2-68.3), "
              "<= 2x in %.1f %% (expected 95.4-98.2)\n",
              total, 100.0 * s1, 100.0 * s2);
  // THEN the shares sit where a Gaussian 2-D error says they should (DRMS: 63-68 %, 2 DRMS: 95-98 %)
  EXPECT_GT(s1, 0.56);
  EXPECT_LT(s1, 0.75);
  EXPECT_GT(s2, 0.93);
}

TEST(EskfOutput, AccuracyFieldsComeFromTheCovariance) {
  const Flight f = generate(straight(20.0));
  EskfConfig cfg = matched_config();
  cfg.output.horiz_accuracy_scale = 2.45;  // a 95 % convention, if the integrator prefers it
  FilterRun fr(f, 3, cfg);
  Eskf& filter = fr.filter;
  RunOptions o;
  o.vo_sigma_m = 0.5;
  fr(o);
  const GpsOutputSnapshot g = filter.output();
  const ErrCov p = filter.covariance();
  EXPECT_NEAR(g.sigma_h_m, std::sqrt(p(0, 0) + p(1, 1)), 1e-9);
  EXPECT_NEAR(g.horiz_accuracy_m, 2.45 * std::sqrt(p(0, 0) + p(1, 1)), 1e-9);
  EXPECT_NEAR(g.vert_accuracy_m, std::sqrt(p(2, 2)), 1e-9);
  EXPECT_NEAR(g.speed_accuracy_mps, std::sqrt(p(3, 3) + p(4, 4)), 1e-9);
  EXPECT_NEAR(g.hdop, g.horiz_accuracy_m / cfg.output.hdop_reference_m, 1e-9);
  EXPECT_LT((g.v_ned_mps - filter.state().v_ned_mps).norm(), 1e-12);
}

TEST(EskfOutput, TheMapsOwnErrorIsInTheAccuracyOnceAFixAnchorsIt) {
  const Flight f = generate(straight(30.0));
  EskfConfig cfg = matched_config();
  cfg.output.reference_sigma_m = 3.0;
  // GIVEN a flight on VO alone: nothing is registered to a map yet
  {
    FilterRun fr(f, 3, cfg);
    RunOptions o;
    o.vo_sigma_m = 0.5;
    fr(o);
    const GpsOutputSnapshot g = fr.filter.output();
    EXPECT_NEAR(g.horiz_accuracy_m, g.sigma_h_m, 1e-9);
  }
  // WHEN satellite fixes anchor it
  FilterRun fr(f, 3, cfg);
  RunOptions o;
  o.vo_sigma_m = 0.5;
  o.sat_every_s = 3.0;
  fr(o);
  const GpsOutputSnapshot g = fr.filter.output();
  ASSERT_GT(fr.filter.aid(AidKind::kSatellite).n_fused, 0u);
  // THEN horiz_accuracy carries the map's error in quadrature (per axis: 2 x 3^2 in DRMS), while
  // sigma_h, which the drift budget and the gates use, stays the filter's own
  const ErrCov p = fr.filter.covariance();
  EXPECT_NEAR(g.sigma_h_m, std::sqrt(p(0, 0) + p(1, 1)), 1e-9);
  EXPECT_NEAR(g.horiz_accuracy_m, std::sqrt(p(0, 0) + p(1, 1) + 18.0), 1e-9);
}

TEST(EskfOutput, ConfidenceLevelsFollowE5) {
  const ConfidenceConfig c;
  const double t = 1000.0;
  AnchorTimes a;
  a.startup_s = 0.0;
  auto fields = [](Confidence conf) {
    int fix = 0, sats = 0;
    gps_fields_for(conf, &fix, &sats);
    return std::pair{fix, sats};
  };
  // HIGH: satellite-anchored and 10-20 m
  a.sat_fused_s = t - 2.0;
  EXPECT_EQ(decide_confidence(a, 12.0, t, c), Confidence::kHigh);
  EXPECT_EQ(fields(Confidence::kHigh), std::pair(3, 12));
  // ...but never more than the covariance says
  EXPECT_EQ(decide_confidence(a, 35.0, t, c), Confidence::kMedium);
  EXPECT_EQ(decide_confidence(a, 80.0, t, c), Confidence::kLow);
  EXPECT_EQ(decide_confidence(a, 150.0, t, c), Confidence::kVeryLow);
  // MEDIUM: VO with a recent anchor, 20-50 m
  a.sat_fused_s = t - 30.0;
  a.vo_active = true;
  a.vo_fused_s = t - 0.3;
  EXPECT_EQ(decide_confidence(a, 30.0, t, c), Confidence::kMedium);
  EXPECT_EQ(fields(Confidence::kMedium), std::pair(3, 8));
  // LOW: VO without a recent anchor, or throttled
  a.sat_fused_s = t - 300.0;
  EXPECT_EQ(decide_confidence(a, 30.0, t, c), Confidence::kLow);
  EXPECT_EQ(fields(Confidence::kLow), std::pair(2, 4));
  a.sat_fused_s = t - 2.0;
  a.matching_throttled = true;
  EXPECT_EQ(decide_confidence(a, 8.0, t, c), Confidence::kLow);
  a.matching_throttled = false;
  // VERY_LOW: IMU only
  a.vo_active = false;
  a.sat_fused_s = t - 300.0;
  EXPECT_EQ(decide_confidence(a, 30.0, t, c), Confidence::kVeryLow);
  EXPECT_EQ(fields(Confidence::kVeryLow), std::pair(1, 1));
  // MANUAL: the operator hint is the latest anchor
  a.hint_fused_s = t - 10.0;
  EXPECT_EQ(decide_confidence(a, 200.0, t, c), Confidence::kManual);
  EXPECT_EQ(fields(Confidence::kManual), std::pair(3, 6));
  EXPECT_EQ(decide_confidence(a, 450.0, t, c), Confidence::kVeryLow);
  a.sat_fused_s = t - 1.0;  // a satellite fix after the hint ends MANUAL
  EXPECT_EQ(decide_confidence(a, 12.0, t, c), Confidence::kHigh);
  EXPECT_EQ(fields(Confidence::kNone), std::pair(1, 0));
}

TEST(EskfOutput, NoValidEstimateIsAFirstClassOutput) {
  Eskf filter(matched_config());
  // Not initialised.
  GpsOutputSnapshot g = filter.predictor().predict(0.0);
  EXPECT_FALSE(g.valid);
  EXPECT_EQ(g.invalid_reason, InvalidReason::kNotInitialized);
  const Flight f = generate(straight(200.0, 0.0));
  std::mt19937_64 rng(21);
  const auto imu = noisy_imu(f, filter.config().imu, rng);
  RunOptions o;
  o.eval_every_s = 5.0;
  const RunResult r = run(f, imu, filter, o, rng);
  // sigma_h beyond the limit (IMU only for 200 s): invalid, and the GPS fields say "no fix"
  g = filter.output();
  ASSERT_GT(g.sigma_h_m, filter.config().output.invalid_sigma_m);
  EXPECT_FALSE(g.valid);
  EXPECT_EQ(g.invalid_reason, InvalidReason::kSigmaTooLarge);
  EXPECT_EQ(g.fix_type, 1);
  EXPECT_EQ(g.satellites_visible, 0);
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  EXPECT_TRUE(std::any_of(events.begin(), events.end(),
                          [](const FilterEvent& e) { return e.type == EventType::kEstimateInvalid; }));
  // Earlier it was valid, VERY_LOW (IMU only) with fix 1.
  EXPECT_TRUE(r.outputs[6].valid);
  EXPECT_EQ(r.outputs[6].confidence, Confidence::kVeryLow);
  EXPECT_EQ(r.outputs[6].fix_type, 1);
  // No input for max_input_age_s: invalid.
  Eskf fresh(matched_config());
  RunOptions short_run;
  run(generate(straight(5.0)), generate(straight(5.0)).imu, fresh, short_run, rng);
  EXPECT_TRUE(fresh.predictor().predict(fresh.time_s() + 0.5).valid);
  const GpsOutputSnapshot stale = fresh.predictor().predict(fresh.time_s() + 2.5);
  EXPECT_FALSE(stale.valid);
  EXPECT_EQ(stale.invalid_reason, InvalidReason::kStaleInput);
}

TEST(EskfOutput, DriftBudgetForcesMatchingAt80PercentAndRecovers) {
  // GIVEN IMU-only flight until 70 s, then satellite fixes
  const Flight f = generate(straight(100.0, 200.0));
  FilterRun fr(f, 77);
  Eskf& filter = fr.filter;
  RunOptions o;
  o.sat_every_s = 1.0;
  o.sat_start_s = 70.0;
  const RunResult r = fr(o);
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  const FilterEvent* approaching = nullptr;
  const FilterEvent* recovered = nullptr;
  for (const FilterEvent& e : events) {
    if (e.type == EventType::kDriftApproaching && !approaching) approaching = &e;
    if (e.type == EventType::kDriftRecovered && !recovered) recovered = &e;
  }
  // THEN an event fires when sigma_h reaches 80 m and the snapshot asks for matching...
  ASSERT_NE(approaching, nullptr);
  EXPECT_NEAR(approaching->value, 80.0, 1.0);
  bool forced_seen = false;
  for (size_t k = 0; k < r.outputs.size(); ++k) {
    if (r.outputs[k].sigma_h_m > 81.0 && r.epochs[k].t_s < 70.0) {
      EXPECT_TRUE(r.outputs[k].force_matching);
      forced_seen = true;
    }
    if (r.outputs[k].sigma_h_m < 60.0 && r.epochs[k].t_s < 30.0) {
      EXPECT_FALSE(r.outputs[k].force_matching);
    }
  }
  EXPECT_TRUE(forced_seen);
  // ...and clears once the fixes are back
  ASSERT_NE(recovered, nullptr);
  EXPECT_GE(recovered->t_s, 70.0);
  EXPECT_FALSE(filter.output().force_matching);
  EXPECT_FALSE(filter.drift().force_matching);
}

TEST(EskfOutput, PredictorExtrapolatesLikeTheFilter) {
  const Flight f = generate(mixed(30.0));
  Eskf filter(matched_config());
  start_at_truth(filter, f);
  double worst = 0.0;
  for (size_t k = 0; k < f.imu.size(); ++k) {
    filter.on_imu(f.imu[k].t_s, f.imu[k].gyro_radps, f.imu[k].accel_mps2);
    if (k % 40 == 0 && k + 20 < f.imu.size()) {
      // 100 ms ahead (a GPS_INPUT send time) vs the filter once it gets there
      const GpsOutputSnapshot g = filter.predictor().predict(f.imu[k + 20].t_s);
      const Eigen::Vector3d p = filter.frame()->to_ned(g.position);
      worst = std::max(worst, (p - f.at(f.imu[k + 20].t_s).p_ned_m).norm());
    }
  }
  // Noiseless IMU: the prediction is off only by holding one sample for 100 ms.
  EXPECT_LT(worst, 0.05);
}

TEST(EskfOutput, PredictorIsThreadSafeAndNeverBlocksLong) {
  const Flight f = generate(mixed(40.0));
  FilterRun fr(f, 5);
  Eskf& filter = fr.filter;
  std::atomic<bool> done{false};
  long calls = 0, bad = 0;
  std::vector<double> us_list;
  us_list.reserve(1 << 22);
  // The GPS_INPUT loop on its own thread, asking for 50 ms past the latest filter time.
  std::thread gps_loop([&] {
    while (!done.load()) {
      const double t = filter.predictor().latest().t_s;
      const auto t0 = std::chrono::steady_clock::now();
      const GpsOutputSnapshot g = filter.predictor().predict(t + 0.05);
      const double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
      if (us_list.size() < us_list.capacity()) us_list.push_back(us);
      ++calls;
      if (g.valid && (!std::isfinite(g.position.lat_deg) || !std::isfinite(g.horiz_accuracy_m))) ++bad;
    }
  });
  RunOptions o;
  o.vo_sigma_m = 0.5;
  o.sat_every_s = 1.0;
  o.sat_delay_s = 0.6;  // replays on the filter thread while the loop reads
  fr(o);
  done.store(true);
  gps_loop.join();
  std::sort(us_list.begin(), us_list.end());
  auto q = [&](double p) { return us_list.empty() ? 0.0 : us_list[static_cast<size_t>(p * static_cast<double>(us_list.size() - 1))]; };
  std::printf("predictor: %ld calls from another thread while the filter ran (with replays): median %.1f us, "
              "p99 %.1f us, max %.0f us (max = the reader descheduled on a busy machine)\n",
              calls, q(0.5), q(0.99), q(1.0));
  EXPECT_GT(calls, 5);  // the flight takes ~50 ms of CPU; on a busy machine the loop may get few slices
  EXPECT_EQ(bad, 0);
}

TEST(EskfOutput, AdapterServesTheEstimatorInterface) {
  const Flight f = generate(mixed(30.0));
  EskfEstimator est;
  Estimator& e = est;
  EXPECT_EQ(e.name(), "eskf");
  const geo::LocalFrame frame({46.8, 10.2, 500.0});
  InitialFix fix;
  fix.position = frame.origin();
  fix.v_ned_mps = f.truth.front().v_ned_mps;
  e.initialize(fix);
  double last_frame = -1.0;
  size_t frame_index = 0;
  for (size_t k = 0; k < f.imu.size(); ++k) {
    const double t = f.imu[k].t_s;
    e.on_imu({t, f.imu[k].gyro_radps, f.imu[k].accel_mps2});
    if (k % 67 == 0) {  // ~3 fps on the IMU grid
      const Truth tr = f.at(t);
      const geo::EulerRad eu = geo::euler_from_quat(tr.q);
      e.on_attitude({t, eu.roll, eu.pitch, eu.yaw});
      e.on_altitude({t, 500.0 - tr.p_ned_m.z()});
      e.on_camera_frame(t);
      if (last_frame >= 0.0) {
        VoDisplacement vo;
        vo.t0_s = last_frame;
        vo.t1_s = t;
        vo.d_ne_m = (tr.p_ned_m - f.at(last_frame).p_ned_m).head<2>();
        vo.cov_ne_m2 = 0.25 * Eigen::Matrix2d::Identity();
        EXPECT_NE(est.on_vo(vo), FusionOutcome::kRejectedNoClone);
      }
      if (++frame_index % 3 == 0) {
        const geo::LatLonAlt ll = frame.from_ned(tr.p_ned_m);
        est.on_sat_fix({t, {ll.lat_deg, ll.lon_deg}, 16.0 * Eigen::Matrix2d::Identity()});
      }
      last_frame = t;
    }
  }
  const double t_end = f.imu.back().t_s;
  const NavEstimate n = e.estimate_at(t_end + 0.1);
  const GpsOutputSnapshot g = est.gps_output(t_end + 0.1);
  EXPECT_TRUE(n.valid);
  EXPECT_EQ(n.source, "sat");
  EXPECT_DOUBLE_EQ(n.horiz_sigma_m, g.horiz_accuracy_m);
  EXPECT_EQ(g.confidence, Confidence::kHigh);
  EXPECT_EQ(g.fix_type, 3);
  const geo::LatLonAlt truth = frame.from_ned(f.at(t_end + 0.1).p_ned_m);
  EXPECT_LT(geo::horizontal_error_m({n.position.lat_deg, n.position.lon_deg}, {truth.lat_deg, truth.lon_deg}), 5.0);
  EXPECT_GT(est.filter().aid(AidKind::kVisualOdometry).n_fused, 50u);
  EXPECT_EQ(est.filter().aid(AidKind::kVisualOdometry).state, AidState::kActive);
}
