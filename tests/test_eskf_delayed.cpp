// Delayed fusion through the history buffer: a satellite fix (or VO displacement) that arrives
// late gives the same state as the same measurement fused on time with the same IMU data;
// out-of-order arrivals, measurements ahead of the IMU, and ones too old for the buffer.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <new>

#include "eskf_test_support.hpp"

using namespace eskf_test;

// Counts heap allocations while g_count is set (this binary only).
namespace {
std::atomic<long> g_allocs{0};
std::atomic<bool> g_count{false};
void* counted_alloc(std::size_t n, std::size_t align) {
  if (g_count.load(std::memory_order_relaxed)) g_allocs.fetch_add(1, std::memory_order_relaxed);
  void* p = align > alignof(std::max_align_t) ? std::aligned_alloc(align, (n + align - 1) / align * align)
                                              : std::malloc(n ? n : 1);
  if (!p) throw std::bad_alloc();
  return p;
}
}  // namespace
void* operator new(std::size_t n) { return counted_alloc(n, 0); }
void* operator new[](std::size_t n) { return counted_alloc(n, 0); }
void* operator new(std::size_t n, std::align_val_t a) { return counted_alloc(n, static_cast<std::size_t>(a)); }
void* operator new[](std::size_t n, std::align_val_t a) { return counted_alloc(n, static_cast<std::size_t>(a)); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace {

double relative_difference(const NominalState& a, const NominalState& b) {
  const NominalVector va = to_vector(a), vb = to_vector(b);
  return (va - vb).cwiseAbs().maxCoeff() / std::max(1.0, va.cwiseAbs().maxCoeff());
}

double relative_difference(const ErrCov& a, const ErrCov& b) {
  return (a - b).cwiseAbs().maxCoeff() / a.cwiseAbs().maxCoeff();
}

}  // namespace

TEST(EskfDelayed, FixFused400MsLateEqualsTheSameFixOnTime) {
  // GIVEN one flight, one IMU stream, one set of measurements (attitude, baro, VO, fixes every 1 s)
  const Flight f = generate(mixed(30.0));
  const EskfConfig cfg = matched_config();
  std::mt19937_64 imu_rng(42);
  const auto imu = noisy_imu(f, cfg.imu, imu_rng);
  RunOptions base;
  base.init_sigma_h_m = 30.0;
  base.sat_every_s = 1.0;
  base.vo_sigma_m = 0.5;
  base.vo_corrected_by_filter = false;  // the same VO measurements in both filters
  base.eval_every_s = 1.0;
  base.eval_offset_s = 0.5;  // evaluate when no fix is in flight
  // WHEN the fixes are fused on time in one filter and 400 ms late in another
  Eskf on_time(cfg), late(cfg);
  RunOptions o_late = base;
  o_late.sat_delay_s = 0.4;
  std::mt19937_64 rng_a(7), rng_b(7);  // the same measurement noise draws
  const RunResult a = run(f, imu, on_time, base, rng_a);
  const RunResult b = run(f, imu, late, o_late, rng_b);
  // THEN every evaluated state and covariance agree to 1e-9 relative (in fact bit for bit)
  ASSERT_EQ(a.epochs.size(), b.epochs.size());
  double worst_x = 0.0, worst_p = 0.0;
  for (size_t k = 0; k < a.epochs.size(); ++k) {
    worst_p = std::max(worst_p, relative_difference(a.epochs[k].p, b.epochs[k].p));
    worst_x = std::max(worst_x, a.epochs[k].error.cwiseAbs().maxCoeff() > 0
                                    ? (a.epochs[k].error - b.epochs[k].error).cwiseAbs().maxCoeff() /
                                          std::max(1.0, a.epochs[k].error.cwiseAbs().maxCoeff())
                                    : 0.0);
  }
  const double final_x = relative_difference(on_time.state(), late.state());
  std::printf("delayed (400 ms) vs on-time: max relative state difference %.3g (final %.3g), covariance %.3g; "
              "replays %llu, max replay steps %llu\n",
              worst_x, final_x, worst_p, static_cast<unsigned long long>(late.counters().replays),
              static_cast<unsigned long long>(late.counters().max_replay_steps));
  EXPECT_LE(worst_x, 1e-9);
  EXPECT_LE(final_x, 1e-9);
  EXPECT_LE(worst_p, 1e-9);
  EXPECT_EQ(on_time.aid(AidKind::kSatellite).n_fused, late.aid(AidKind::kSatellite).n_fused);
  EXPECT_GT(late.counters().replays, 20u);
  // ...and the fixes did matter: the error is small compared with the start-up error
  EXPECT_LT(a.horiz_error_m.back(), 10.0);
}

TEST(EskfDelayed, LateVoDisplacementsAreExactToo) {
  const Flight f = generate(mixed(20.0));
  const EskfConfig cfg = matched_config();
  std::mt19937_64 imu_rng(43);
  const auto imu = noisy_imu(f, cfg.imu, imu_rng);
  RunOptions base;
  base.vo_sigma_m = 0.5;
  base.vo_corrected_by_filter = false;  // the same VO measurements in both filters
  base.sat_every_s = 2.0;
  base.sat_delay_s = 0.9;
  RunOptions late_vo = base;
  late_vo.vo_delay_s = 0.55;  // arrives after the next frame: the clone must survive
  Eskf a(cfg), b(cfg);
  std::mt19937_64 ra(3), rb(3);
  run(f, imu, a, base, ra);
  run(f, imu, b, late_vo, rb);
  EXPECT_LE(relative_difference(a.state(), b.state()), 1e-9);
  EXPECT_LE(relative_difference(a.covariance(), b.covariance()), 1e-9);
  EXPECT_EQ(a.aid(AidKind::kVisualOdometry).n_fused, b.aid(AidKind::kVisualOdometry).n_fused);
  EXPECT_GT(b.aid(AidKind::kVisualOdometry).n_fused, 50u);
}

namespace {

// A filter flown straight for `seconds` (IMU at 200 Hz), attitude at start.
void fly(Eskf& filter, const Flight& f, const std::vector<Sample>& imu, double seconds) {
  InitialFix fix;
  fix.t_s = f.truth.front().t_s;
  fix.position = {46.8, 10.2, 500.0};
  fix.v_ned_mps = f.truth.front().v_ned_mps;
  filter.initialize(fix);
  const geo::EulerRad e = geo::euler_from_quat(f.truth.front().q);
  filter.fuse_attitude(fix.t_s, e);
  for (const Sample& s : imu) {
    if (s.t_s > fix.t_s + seconds) break;
    filter.on_imu(s.t_s, s.gyro_radps, s.accel_mps2);
  }
}

}  // namespace

TEST(EskfDelayed, OutOfOrderArrivalsGiveTheSameResult) {
  // GIVEN two fixes at 3.0 s and 3.5 s, WHEN one filter gets them in order and another reversed
  const Flight f = generate(straight(6.0));
  const auto& imu = f.imu;
  Eskf a(matched_config()), b(matched_config());
  fly(a, f, imu, 4.0);
  fly(b, f, imu, 4.0);
  const Eigen::Matrix2d r = 16.0 * Eigen::Matrix2d::Identity();
  const Eigen::Vector2d z1 = f.at(3.0).p_ned_m.head<2>() + Eigen::Vector2d(3, -2);
  const Eigen::Vector2d z2 = f.at(3.5).p_ned_m.head<2>() + Eigen::Vector2d(-1, 4);
  a.fuse_position_ne(3.0, z1, r);
  a.fuse_position_ne(3.5, z2, r);
  b.fuse_position_ne(3.5, z2, r);
  b.fuse_position_ne(3.0, z1, r);
  // THEN the states agree exactly
  EXPECT_LE(relative_difference(a.state(), b.state()), 1e-12);
  EXPECT_LE(relative_difference(a.covariance(), b.covariance()), 1e-12);
}

TEST(EskfDelayed, MeasurementAheadOfTheImuIsQueuedThenFused) {
  const Flight f = generate(straight(4.0));
  Eskf filter(matched_config());
  fly(filter, f, f.imu, 1.0);
  const double t = filter.time_s() + 0.0123;
  EXPECT_EQ(filter.fuse_position_ne(t, f.at(t).p_ned_m.head<2>(), 4.0 * Eigen::Matrix2d::Identity()),
            FusionOutcome::kQueued);
  EXPECT_EQ(filter.aid(AidKind::kSatellite).n_received, 0u);
  for (const Sample& s : f.imu) {
    if (s.t_s > filter.time_s() && s.t_s < t + 0.02) filter.on_imu(s.t_s, s.gyro_radps, s.accel_mps2);
  }
  EXPECT_EQ(filter.aid(AidKind::kSatellite).n_fused, 1u);
}

TEST(EskfDelayed, MeasurementOlderThanTheHistoryIsRejectedAndCounted) {
  const Flight f = generate(straight(5.0));
  Eskf filter(matched_config());
  fly(filter, f, f.imu, 4.0);
  const double t = filter.time_s() - filter.config().history_s - 0.1;
  EXPECT_EQ(filter.fuse_position_ne(t, f.at(t).p_ned_m.head<2>(), 4.0 * Eigen::Matrix2d::Identity()),
            FusionOutcome::kRejectedTooLate);
  EXPECT_EQ(filter.counters().too_late, 1u);
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  EXPECT_TRUE(std::any_of(events.begin(), events.end(),
                          [](const FilterEvent& e) { return e.type == EventType::kMeasurementTooLate; }));
  // A fix 1.0 s late is still fused.
  const double ok = filter.time_s() - 1.0;
  EXPECT_EQ(filter.fuse_position_ne(ok, f.at(ok).p_ned_m.head<2>(), 4.0 * Eigen::Matrix2d::Identity()),
            FusionOutcome::kFused);
}

TEST(EskfDelayed, HistoryBufferIsBoundedAndAllocatedOnce) {
  Eskf filter;
  const size_t bytes = filter.history_memory_bytes();
  std::printf("history buffer: %.1f KiB (1.5 s at up to 400 Hz, checkpoint every 8 epochs)\n",
              static_cast<double>(bytes) / 1024.0);
  EXPECT_LT(bytes, 2u << 20);
  const Flight f = generate(straight(20.0));
  fly(filter, f, f.imu, 20.0);
  EXPECT_EQ(filter.history_memory_bytes(), bytes);
}

TEST(EskfDelayed, NoHeapAllocationPerStepOrUpdate) {
  {
    // The counter sees allocations at all.
    g_count.store(true);
    std::vector<double>* v = new std::vector<double>(10);
    g_count.store(false);
    delete v;
    ASSERT_EQ(g_allocs.exchange(0), 2);
  }
  // GIVEN a filter warmed up with every kind of input
  const Flight f = generate(mixed(20.0));
  Eskf filter(matched_config());
  start_at_truth(filter, f);
  filter.mark_frame(0.0);
  double last_frame = 0.0;
  long during = 0;
  for (size_t k = 0; k < f.imu.size(); ++k) {
    // WHEN, after 5 s, IMU steps, attitude, baro, VO, clones and 400 ms late fixes keep coming
    if (k == 1000) g_count.store(true);
    const double t = f.imu[k].t_s;
    filter.on_imu(t, f.imu[k].gyro_radps, f.imu[k].accel_mps2);
    if (k % 67 == 0 && k > 0) {
      const Truth tr = f.at(t);
      filter.fuse_attitude(t, geo::euler_from_quat(tr.q));
      filter.fuse_altitude(t, 500.0 - tr.p_ned_m.z());
      filter.fuse_vo(last_frame, t, (tr.p_ned_m - f.at(last_frame).p_ned_m).head<2>(), 0.25 * Eigen::Matrix2d::Identity());
      filter.mark_frame(t);
      last_frame = t;
    }
    if (k % 200 == 0 && k > 100) {
      const double tm = t - 0.4;
      filter.fuse_position_ne(tm, f.at(tm).p_ned_m.head<2>(), 16.0 * Eigen::Matrix2d::Identity());
    }
    if (k == 1000 + 2000) {
      during = g_allocs.load();
      g_count.store(false);
    }
  }
  g_count.store(false);
  // THEN nothing was allocated on the heap
  EXPECT_EQ(during, 0);
  EXPECT_GT(filter.aid(AidKind::kSatellite).n_fused, 5u);
}

TEST(EskfDelayed, AQueuedCameraFixReportsTheGatesDecisionWhenTheImuPassesIt) {
  // GIVEN a filter whose IMU has just reached a frame's stamp t, and two camera fixes (lever > 0)
  // for it that arrive at once: one at the true position, one 400 m off with a 3 m sigma
  const Flight f = generate(straight(4.0));
  Eskf filter(matched_config());
  fly(filter, f, f.imu, 2.0);
  const double t = filter.time_s(), w = filter.config().camera_time.rate_window_s;
  const geo::LocalFrame frame({46.8, 10.2, 500.0});
  const auto at = [&](const Eigen::Vector2d& ne) {
    const geo::LatLonAlt p = frame.from_ned({ne.x(), ne.y(), 0.0});
    return geo::LatLon{p.lat_deg, p.lon_deg};
  };
  const Eigen::Vector2d truth = f.at(t).p_ned_m.head<2>();
  const Eigen::Matrix2d r = 9.0 * Eigen::Matrix2d::Identity();
  const CameraPointing camera{500.0, false};
  ASSERT_EQ(filter.fuse_satellite(t, at(truth), r, camera), FusionOutcome::kQueued);
  const uint64_t good = filter.last_submitted_seq();
  ASSERT_EQ(filter.fuse_satellite(t, at(truth + Eigen::Vector2d(400.0, 0.0)), r, camera), FusionOutcome::kQueued);
  const uint64_t wrong = filter.last_submitted_seq();
  ASSERT_NE(good, wrong);
  std::vector<QueuedOutcome> decided;
  auto feed = [&](double until_s) {
    for (const Sample& s : f.imu)
      if (s.t_s > filter.time_s() && s.t_s <= until_s) filter.on_imu(s.t_s, s.gyro_radps, s.accel_mps2);
  };
  // WHEN the IMU has not yet covered t + rate_window_s, nothing is decided...
  feed(t + w - 0.01);
  EXPECT_EQ(filter.take_queued_outcomes(decided), 0u);
  // ...and once it has
  feed(t + w + 0.01);
  filter.take_queued_outcomes(decided);
  // THEN each fix's outcome comes back under its ticket: the true one fused, the wrong one gated out
  const auto outcome_of = [&](uint64_t seq) {
    for (const QueuedOutcome& d : decided)
      if (d.seq == seq) return d.outcome;
    return FusionOutcome::kNone;
  };
  EXPECT_EQ(outcome_of(good), FusionOutcome::kFused);
  EXPECT_EQ(outcome_of(wrong), FusionOutcome::kRejectedGate);
  // ...once: a later replay through them does not report them again
  decided.clear();
  const double late = filter.time_s() - 0.3;
  filter.fuse_position_ne(late, f.at(late).p_ned_m.head<2>(), 16.0 * Eigen::Matrix2d::Identity());
  EXPECT_EQ(filter.take_queued_outcomes(decided), 0u);
  // AND a restart drops what was still queued with its outcome
  ASSERT_EQ(filter.fuse_satellite(filter.time_s(), at(truth), r, camera), FusionOutcome::kQueued);
  const uint64_t dropped = filter.last_submitted_seq();
  fly(filter, f, f.imu, 0.5);
  decided.clear();
  filter.take_queued_outcomes(decided);
  EXPECT_EQ(outcome_of(dropped), FusionOutcome::kNone);
  EXPECT_EQ(filter.aid(AidKind::kSatellite).n_received, 0u);
}

TEST(EskfDelayed, TheAttitudeBetweenTwoImuSamplesIsTurnedByTheHeldRate) {
  // GIVEN a filter flown on exact IMU through the mixed profile's turns and climbs
  const Flight f = generate(mixed(20.0));
  Eskf filter(matched_config());
  fly(filter, f, f.imu, 0.0);
  double turned_sum = 0.0, held_sum = 0.0;
  int n = 0;
  for (const Sample& s : f.imu) {
    if (s.t_s <= filter.time_s()) continue;
    filter.on_imu(s.t_s, s.gyro_radps, s.accel_mps2);
    if (s.gyro_radps.norm() < 0.1) continue;
    // WHEN asked for the attitude 4 ms past its epoch (an AHRS stamp between two 5 ms IMU samples)
    const double t = filter.time_s() + 0.004;
    const Eigen::Quaterniond truth = f.at(t).q;
    turned_sum += truth.angularDistance(filter.q_body_to_ned_at(t));
    held_sum += truth.angularDistance(filter.state().q_body_to_ned);
    ++n;
  }
  ASSERT_GT(n, 100);
  std::printf("[attitude at] %d samples in turns: mean error %.4f deg turned by the held rate, %.4f deg as held\n", n,
              turned_sum / n / kDeg, held_sum / n / kDeg);
  // THEN the attitude turned by the held rate is far closer to the truth there than the epoch's own
  EXPECT_LT(turned_sum, 0.3 * held_sum);
}

TEST(ImuRing, MeanGyroHoldsEachSampleUntilTheNext) {
  // GIVEN samples of 1, 3 and 5 rad/s about x at 0, 10 and 30 ms, and an epoch without one at 20 ms
  ImuRing ring;
  ring.reset(8);
  auto push = [&](double t_s, double wx, bool has) {
    ImuRecord r;
    r.t_s = t_s;
    r.gyro_radps = Eigen::Vector3d(wx, 0.0, 0.0);
    r.has_sample = has;
    ring.push(r);
  };
  push(0.00, 1.0, true);
  push(0.01, 3.0, true);
  push(0.02, 0.0, false);
  push(0.03, 5.0, true);
  // THEN over [5, 35] ms: (5 ms x 1 + 10 ms x 3 + 5 ms x 5) / 20 ms = 3 (the 20-30 ms epoch has no sample)
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  ASSERT_TRUE(ring.mean_gyro(0.005, 0.035, &mean));
  EXPECT_NEAR(mean.x(), 3.0, 1e-12);
  // ...the last sample holds past the newest epoch, and an empty interval or one before any sample has no mean
  ASSERT_TRUE(ring.mean_gyro(0.04, 0.05, &mean));
  EXPECT_NEAR(mean.x(), 5.0, 1e-12);
  EXPECT_FALSE(ring.mean_gyro(0.02, 0.02, &mean));
  EXPECT_FALSE(ring.mean_gyro(0.021, 0.029, &mean));
}

TEST(DropOldestRing, KeepsTheNewestInOrderAndSaysWhenItDroppedOne) {
  // GIVEN a ring of 3
  DropOldestRing<int> ring;
  ring.reset(3);
  // WHEN 1..3 go in, nothing is dropped; 4 and 5 drop 1 and 2
  for (int v = 1; v <= 3; ++v) EXPECT_TRUE(ring.push(v));
  EXPECT_FALSE(ring.push(4));
  EXPECT_FALSE(ring.push(5));
  // THEN taking gives 3, 4, 5 oldest first and empties it
  std::vector<int> out{0};
  EXPECT_EQ(ring.take(out), 3u);
  EXPECT_EQ(out, (std::vector<int>{0, 3, 4, 5}));
  EXPECT_EQ(ring.size(), 0u);
  // ...after wrapping it still keeps order, and clear() forgets what was there
  EXPECT_TRUE(ring.push(6));
  EXPECT_TRUE(ring.push(7));
  out.clear();
  ring.take(out);
  EXPECT_EQ(out, (std::vector<int>{6, 7}));
  ring.push(8);
  ring.clear();
  out.clear();
  EXPECT_EQ(ring.take(out), 0u);
  EXPECT_TRUE(out.empty());
}

TEST(EskfDelayed, CameraMeasurementsWaitForTheImuOverTheirExposure) {
  // GIVEN a filter whose IMU has just reached a frame's stamp t, and a matcher heading for that frame
  const Flight f = generate(mixed(4.0));
  Eskf on_time(matched_config()), late(matched_config());
  fly(on_time, f, f.imu, 2.0);
  fly(late, f, f.imu, 2.0);
  const double t = on_time.time_s(), w = on_time.config().camera_time.rate_window_s;
  const double yaw = geo::euler_from_quat(f.at(t).q).yaw + 0.2 * kDeg;
  // WHEN it arrives at once: it waits while the IMU has not covered t + rate_window_s...
  EXPECT_EQ(on_time.fuse_heading(t, yaw, 0.3 * kDeg), FusionOutcome::kQueued);
  auto feed = [&](Eskf& filter, double until_s) {
    for (const Sample& s : f.imu) {
      if (s.t_s > filter.time_s() && s.t_s <= until_s) filter.on_imu(s.t_s, s.gyro_radps, s.accel_mps2);
    }
  };
  feed(on_time, t + w - 0.01);
  EXPECT_EQ(on_time.aid(AidKind::kHeading).n_received, 0u);
  // ...and is fused at its own time once it has
  feed(on_time, t + w + 0.01);
  EXPECT_EQ(on_time.aid(AidKind::kHeading).n_fused, 1u);
  // THEN it is the same as the heading arriving 0.5 s late, bit for bit
  feed(late, t + 0.5);
  EXPECT_EQ(late.fuse_heading(t, yaw, 0.3 * kDeg), FusionOutcome::kFused);
  feed(on_time, t + 0.5);
  EXPECT_EQ(relative_difference(on_time.state(), late.state()), 0.0);
  EXPECT_EQ(relative_difference(on_time.covariance(), late.covariance()), 0.0);
}
