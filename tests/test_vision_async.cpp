// Keyframe policy, the asynchronous match worker (never blocks, bounded, results stamped with the
// frame time), the match budget (cheap failure) and the re-localization search logic (ranked regions,
// widening, operator hint, events, capped plans).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <chrono>
#include <set>
#include <thread>

#include "vision/keyframe_policy.hpp"
#include "vision/match_budget.hpp"
#include "vision/match_worker.hpp"
#include "vision/relocalization.hpp"
#include "vision_test_support.hpp"

using namespace orthonav;
using namespace orthonav::vision;

namespace {

int count_matches(KeyframePolicy& p, KeyframeInputs in, int frames) {
  int n = 0;
  for (int i = 0; i < frames; ++i) {
    in.frame_index = i;
    n += p.decide(in).match;
  }
  return n;
}

// Pretends to match: takes `delay`, succeeds when the request's prior is north of 0 deg.
class SlowMatcher final : public SatelliteMatcher {
 public:
  explicit SlowMatcher(std::chrono::milliseconds d) : delay(d) {}
  std::chrono::milliseconds delay;
  std::atomic<int> calls{0};
  std::string name() const override { return "slow"; }
  SatelliteFix match(const MatchRequest& r, const maps::MapSource&) override {
    ++calls;
    std::this_thread::sleep_for(delay);
    SatelliteFix f;
    f.t_frame_s = r.t_frame_s;
    f.ok = r.predicted.lat_deg > 0;
    f.reason = f.ok ? NoFixReason::kNone : NoFixReason::kWeakPeak;
    f.position = r.predicted;
    return f;
  }
};

double ne_distance(const geo::LatLon& a, const geo::LatLon& b) { return geo::horizontal_error_m(a, b); }

}  // namespace

TEST(KeyframePolicy, PeriodicThermalAndUrgent) {
  KeyframePolicy p;
  EXPECT_EQ(count_matches(p, {}, 50), 10);  // every 5th frame
  p.reset();
  KeyframeInputs warm;
  warm.thermal = ThermalLevel::kWarm;
  EXPECT_EQ(count_matches(p, warm, 48), 6);  // every 8th
  p.reset();
  KeyframeInputs hot;
  hot.thermal = ThermalLevel::kHot;
  EXPECT_EQ(count_matches(p, hot, 48), 4);  // every 12th
  p.reset();
  KeyframeInputs crit;
  crit.thermal = ThermalLevel::kCritical;
  crit.vo_lost = true;
  EXPECT_EQ(count_matches(p, crit, 30), 0);  // >80 C: VO + IMU only
  p.reset();
  KeyframeInputs drift;
  drift.horiz_sigma_m = 75.0;  // 70 % of the 100 m budget
  EXPECT_EQ(count_matches(p, drift, 20), 20);
  p.reset();
  KeyframeInputs lost;
  lost.vo_lost = true;
  lost.thermal = ThermalLevel::kHot;
  EXPECT_EQ(count_matches(p, lost, 21), 7);  // urgent but hot: every 3rd
  p.reset();
  KeyframeInputs reloc;
  reloc.relocalizing = true;
  EXPECT_EQ(p.decide(reloc).reason, "relocalizing");
  // A match the worker could not take is retried on the next frame.
  p.reset();
  KeyframeInputs in;
  in.frame_index = 0;
  EXPECT_TRUE(p.decide(in).match);
  p.cancel_last();
  in.frame_index = 1;
  EXPECT_TRUE(p.decide(in).match);
  in.frame_index = 2;
  EXPECT_FALSE(p.decide(in).match);
}

TEST(MatchWorker, NeverBlocksAndStampsFrameTime) {
  SlowMatcher slow(std::chrono::milliseconds(300));
  const vtest::ImageMapSource map(cv::Mat(10, 10, CV_8UC3), {1, 0}, {0, 1});
  MatchWorker worker(slow, map, 2);
  double worst_submit_ms = 0;
  const auto t_all = std::chrono::steady_clock::now();
  for (int i = 0; i < 6; ++i) {
    MatchJob job;
    job.id = std::uint64_t(i);
    job.request.t_frame_s = 10.0 + i;
    job.request.predicted = {1.0, 1.0};
    job.request.image = cv::Mat(720, 960, CV_8UC3, cv::Scalar::all(i));
    const auto t0 = std::chrono::steady_clock::now();
    worker.submit(std::move(job));
    worst_submit_ms = std::max(worst_submit_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  // A copy of the frame, never a wait for the match in progress (generous for a loaded machine).
  EXPECT_LT(worst_submit_ms, 100.0);
  const double all_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_all).count();
  EXPECT_LT(all_ms, 250.0);
  ASSERT_TRUE(worker.wait_idle(5.0));
  const auto out = worker.poll();
  EXPECT_EQ(worker.submitted(), 6u);
  EXPECT_GE(worker.dropped(), 2u);  // bounded queue of 2 behind a running match
  // Every job comes back once: matched, or reported as dropped (so nobody waits for it forever).
  EXPECT_EQ(out.size(), 6u);
  std::uint64_t dropped = 0;
  std::set<std::uint64_t> ids;
  for (const auto& o : out) {
    ids.insert(o.id);
    EXPECT_EQ(o.fix.t_frame_s, 10.0 + double(o.id));
    EXPECT_EQ(o.fix.ok, !o.dropped);
    dropped += o.dropped;
  }
  EXPECT_EQ(ids.size(), 6u);
  EXPECT_EQ(dropped, worker.dropped());
  EXPECT_EQ(out.back().id, 5u);  // the newest request always survives
  EXPECT_FALSE(out.back().dropped);
  EXPECT_TRUE(worker.poll().empty());
}

TEST(MatchWorker, ShutsDownWhileBusy) {
  SlowMatcher slow(std::chrono::milliseconds(100));
  const vtest::ImageMapSource map(cv::Mat(10, 10, CV_8UC3), {1, 0}, {0, 1});
  const auto t0 = std::chrono::steady_clock::now();
  {
    MatchWorker worker(slow, map, 3);
    for (int i = 0; i < 3; ++i) {
      MatchJob job;
      job.request.image = cv::Mat(10, 10, CV_8UC3);
      worker.submit(std::move(job));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  // Finishes only the match in progress.
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 0.5);
  EXPECT_EQ(slow.calls.load(), 1);
}

TEST(Relocalizer, NormalModeThenSearchAfterRejectedStreak) {
  Relocalizer r;
  const geo::LatLon dr{47.0, 8.0};
  const Eigen::Matrix2d cov = Eigen::Matrix2d::Identity() * 400.0;
  KeyframePlan p = r.plan_keyframe(1.0, dr, cov);
  ASSERT_EQ(p.regions.size(), 1u);
  EXPECT_FALSE(p.searching);
  EXPECT_EQ(p.regions[0].radius_m, 0.0);  // the matcher's own 3 sigma
  r.on_result(p.id, false, 1.0);
  EXPECT_FALSE(r.searching());
  p = r.plan_keyframe(2.0, dr, cov);
  r.on_result(p.id, false, 2.0);
  EXPECT_TRUE(r.searching());  // two rejected keyframes in a row
  auto ev = r.take_events();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, RelocEvent::Kind::kSearchStarted);

  // Searching: three regions per keyframe, best (nearest the dead-reckoned position) first.
  double max_offset = 0;
  for (int k = 0; k < 12; ++k) {
    p = r.plan_keyframe(3.0 + k, dr, cov);
    ASSERT_EQ(p.regions.size(), 3u);
    double last_offset = -1;
    for (const auto& reg : p.regions) {
      EXPECT_GE(reg.offset_m, last_offset - 1e-6);
      last_offset = reg.offset_m;
      max_offset = std::max(max_offset, reg.offset_m);
      EXPECT_EQ(reg.radius_m, RelocOptions{}.region_radius_m);  // 3 sigma (60 m) is smaller
      EXPECT_NEAR(ne_distance(reg.center, dr), reg.offset_m, 1.0);
    }
    // Every keyframe retries the dead-reckoned position itself (new ground, maybe no cloud now).
    EXPECT_NEAR(p.regions[0].offset_m, 0.0, 1e-6);
    EXPECT_GT(p.regions[1].offset_m, 0.5 * RelocOptions{}.region_radius_m);
    for (std::size_t i = 0; i < p.regions.size(); ++i) r.on_result(p.id, false, 3.0 + k);
  }
  EXPECT_GT(max_offset, RelocOptions{}.initial_search_radius_m);  // widened beyond the first disc
  EXPECT_GT(r.current_search_radius_m(), RelocOptions{}.initial_search_radius_m);
  // Requests: at 3 failed keyframes, then every 3 more (2 normal + 12 searching = 14 failures).
  ev = r.take_events();
  int requests = 0;
  for (const auto& e : ev) requests += e.kind == RelocEvent::Kind::kRelocalizationRequest;
  EXPECT_EQ(requests, 4);  // at 3, 6, 9, 12
  EXPECT_EQ(r.consecutive_failures(), 14);

  // A fix from any region re-anchors.
  p = r.plan_keyframe(20.0, dr, cov);
  r.on_result(p.id, false, 20.0);
  r.on_result(p.id, true, 20.0);
  r.on_result(p.id, false, 20.0);  // late result of a decided keyframe: ignored
  EXPECT_FALSE(r.searching());
  EXPECT_EQ(r.consecutive_failures(), 0);
  ev = r.take_events();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, RelocEvent::Kind::kReanchored);
  EXPECT_EQ(r.plan_keyframe(21.0, dr, cov).regions.size(), 1u);
}

TEST(Relocalizer, VoLossAndOperatorHint) {
  Relocalizer r;
  const Eigen::Matrix2d cov = Eigen::Matrix2d::Identity() * 2500.0;
  geo::LatLon dr{46.8, 10.2};
  r.on_vo(5.0, false);
  EXPECT_FALSE(r.searching());
  r.on_vo(6.0, true);
  EXPECT_TRUE(r.searching());
  // Operator says we are 2 km east of the dead-reckoned position; the aircraft then flies 300 m north.
  const geo::LatLon hint = geo::destination(dr, 90.0, 2000.0);
  r.on_operator_hint(7.0, hint, dr);
  dr = geo::destination(dr, 0.0, 300.0);
  const geo::LatLon hint_now = geo::destination(hint, 0.0, 300.0);
  int regions = 0;
  for (int k = 0; k < 3; ++k) {
    const KeyframePlan p = r.plan_keyframe(8.0 + k, dr, cov);
    EXPECT_TRUE(p.around_hint);
    for (const auto& reg : p.regions) {
      ++regions;
      const geo::LocalFrame f({hint_now.lat_deg, hint_now.lon_deg, 0});
      const Eigen::Vector3d ned = f.to_ned({reg.center.lat_deg, reg.center.lon_deg, 0});
      EXPECT_LE(std::abs(ned.x()), 500.0 + 1.0);  // +-500 m around the (carried) hint
      EXPECT_LE(std::abs(ned.y()), 500.0 + 1.0);
    }
    for (std::size_t i = 0; i < p.regions.size(); ++i) r.on_result(p.id, false, 8.0 + k);
  }
  EXPECT_EQ(regions, 9);
  // The hint square's 9 cells of 333 m: the centre (hint) each keyframe plus 2 of the 8 outer cells.
  for (int k = 3; k < 5; ++k) {
    const KeyframePlan p = r.plan_keyframe(8.0 + k, dr, cov);
    ASSERT_EQ(p.regions.size(), 3u);
    EXPECT_LT(ne_distance(p.regions[0].center, hint_now), 1.0);
    for (std::size_t i = 0; i < p.regions.size(); ++i) r.on_result(p.id, false, 8.0 + k);
  }
  // Then it widens around the hint.
  const KeyframePlan wider = r.plan_keyframe(12.0, dr, cov);
  ASSERT_EQ(wider.regions.size(), 3u);
  EXPECT_GT(ne_distance(wider.regions[1].center, hint_now), 300.0);
  EXPECT_LT(ne_distance(wider.regions[1].center, hint_now), 1300.0);
  bool hint_event = false;
  for (const auto& e : r.take_events()) hint_event |= e.kind == RelocEvent::Kind::kHintReceived;
  EXPECT_TRUE(hint_event);
}

TEST(Relocalizer, SkipsRegionsWithoutImagery) {
  // Imagery only north of the dead-reckoned position.
  const geo::LatLon dr{10.0, 20.0};
  const vtest::ImageMapSource north(cv::Mat(10, 10, CV_8UC3), {10.2, 19.8}, {10.0005, 20.2});
  Relocalizer r({}, &north);
  r.on_vo(0.0, true);
  for (int k = 0; k < 4; ++k) {
    const KeyframePlan p = r.plan_keyframe(k, dr, Eigen::Matrix2d::Identity() * 100.0);
    ASSERT_FALSE(p.regions.empty());
    for (const auto& reg : p.regions) EXPECT_GT(reg.center.lat_deg, 10.0);
    for (std::size_t i = 0; i < p.regions.size(); ++i) r.on_result(p.id, false, k);
  }
}

TEST(MatchBudget, BurstThenSustainedRate) {
  MatchBudget b({.requests_per_s = 2.4, .burst = 9.0});
  EXPECT_EQ(b.available(0.0), 9);  // starts full
  b.spend(9);
  EXPECT_EQ(b.available(0.0), 0);
  EXPECT_EQ(b.available(1.0), 2);  // 2.4 per second of flight
  b.spend(2);
  EXPECT_EQ(b.available(1.0), 0);  // time did not advance: nothing refilled
  EXPECT_EQ(b.available(0.5), 0);  // nor going back
  EXPECT_EQ(b.available(std::nan("")), 0);
  EXPECT_EQ(b.available(100.0), 9);  // never more than the burst
  // Matching every frame at 3 fps with three regions a keyframe, for 60 s: bounded by the rate.
  int spent = 0;
  for (int i = 0; i < 180; ++i) {
    const int n = std::min(3, b.available(100.0 + i / 3.0));
    b.spend(n);
    spent += n;
  }
  EXPECT_LE(spent, 9 + int(2.4 * 60.0) + 1);
  EXPECT_GE(spent, int(2.4 * 60.0) - 1);
  // Rate 0: unbounded.
  MatchBudget off({.requests_per_s = 0.0, .burst = 0.0});
  off.spend(1000);
  EXPECT_GT(off.available(0.0), 1000);
}

// The budget bounds work, not requests: a large or wide match is charged its estimated work, a
// small one is refunded (#11 cheap failure; the model is MatchBudgetOptions').
TEST(MatchBudget, SettlesEachMatchOnItsEstimatedWork) {
  const MatchBudgetOptions o;
  // The work model: a 3-heading match on a 900 px coarse window and a 400 px fine one, 2 Mpx read...
  MatchDiagnostics big;
  big.yaw_hypotheses = 3, big.coarse_window_px = 900, big.fine_window_px = 400, big.source_px_read = 2'000'000;
  const double big_ms = o.coarse_ms_per_mpx * 3 * 0.81 + o.fine_ms_per_mpx * 0.16 + o.source_ms_per_mpx * 2.0;
  EXPECT_NEAR(estimated_match_ms(o, big), big_ms, 1e-9);
  // ...one that stopped before cutting a window costs nothing
  EXPECT_EQ(estimated_match_ms(o, MatchDiagnostics{}), 0.0);
  MatchDiagnostics small;
  small.yaw_hypotheses = 1, small.coarse_window_px = 300, small.fine_window_px = 0, small.source_px_read = 100'000;
  ASSERT_LT(estimated_match_ms(o, small), 0.25 * o.reference_request_ms);
  ASSERT_GT(big_ms, 4.0 * o.reference_request_ms);
  // GIVEN a full bucket, WHEN one request is paid and a large window comes back, THEN the difference
  // is charged (into debt if need be: nothing is allowed until it has refilled)...
  MatchBudget b(o);
  EXPECT_EQ(b.available(0.0), 9);
  b.spend(1);
  b.settle(big);
  EXPECT_EQ(b.available(0.0), int(std::floor(9.0 - big_ms / o.reference_request_ms + 1e-9)));
  for (int i = 0; i < 3; ++i) b.spend(1), b.settle(big);
  EXPECT_LT(b.available(0.0), 0);
  EXPECT_GE(b.available(0.0), -9);  // debt is bounded by one burst
  // ...and small windows are refunded: over 60 s they get three times the rate's count and more
  MatchBudget c(o);
  int requests = 0;
  for (int i = 0; i < 180; ++i) {
    const int n = std::min(3, c.available(i / 3.0));
    for (int k = 0; k < n; ++k) c.spend(1), c.settle(small), ++requests;
  }
  EXPECT_GT(requests, 3 * int(2.4 * 60.0));
  EXPECT_LE(requests, 3 * 180);
}

// A capped plan keeps the candidates it could not try next in line: the search covers the same
// regions in the same order, only more slowly.
TEST(Relocalizer, CappedPlansDoNotSkipCandidates) {
  const geo::LatLon dr{47.0, 8.0};
  const Eigen::Matrix2d cov = Eigen::Matrix2d::Identity() * 400.0;
  auto start_search = [&](Relocalizer& r) {
    for (int k = 0; k < 2; ++k) r.on_result(r.plan_keyframe(1.0 + k, dr, cov).id, false, 1.0 + k);
    ASSERT_TRUE(r.searching());
  };
  auto offsets = [&](int cap, int keyframes) {
    Relocalizer r;
    start_search(r);
    std::vector<double> out;
    for (int k = 0; k < keyframes; ++k) {
      const KeyframePlan p = r.plan_keyframe(3.0 + k, dr, cov, cap);
      EXPECT_LE(int(p.regions.size()), cap);
      EXPECT_FALSE(p.regions.empty());
      EXPECT_NEAR(p.regions[0].offset_m, 0.0, 1e-6);  // the dead-reckoned position first, always
      for (std::size_t i = 1; i < p.regions.size(); ++i) out.push_back(p.regions[i].offset_m);
      for (std::size_t i = 0; i < p.regions.size(); ++i) r.on_result(p.id, false, 3.0 + k);
    }
    return out;
  };
  const std::vector<double> full = offsets(3, 6);  // 12 candidates beyond the centre
  const std::vector<double> capped = offsets(2, 12);
  ASSERT_EQ(full.size(), 12u);
  ASSERT_EQ(capped.size(), 12u);
  for (std::size_t i = 0; i < full.size(); ++i) EXPECT_NEAR(capped[i], full[i], 1e-9) << i;
  // A cap of 0 plans nothing (and counts as a failed keyframe).
  Relocalizer r;
  start_search(r);
  const int before = r.consecutive_failures();
  EXPECT_TRUE(r.plan_keyframe(10.0, dr, cov, 0).regions.empty());
  EXPECT_EQ(r.consecutive_failures(), before + 1);
}
