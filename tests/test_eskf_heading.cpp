// The autopilot's heading bias as an ESKF state (issue #10 item 1): the AHRS reports true yaw plus
// a random-walk bias, the satellite matcher measures the true yaw at keyframes; over 50 simulated
// runs the bias's NEES lies inside its 95 % band, a 5 deg bias is learned as well as none, a 10 deg one
// (beyond the prior) is re-anchored by agreeing headings, wrong or invalid heading measurements are
// refused, and a restart starts from a saved bias.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "eskf_test_support.hpp"

using namespace eskf_test;

namespace {

struct HeadingRun {
  RunResult r;
  double final_bias_rad = 0.0, final_sigma_rad = 0.0;
  uint32_t heading_fused = 0;
};

// A 240 s flight with turns, climbs and wind: VO (unless vo_sigma_m is 0), a satellite fix and a
// matcher heading every 3 s.
HeadingRun fly(uint64_t seed, std::optional<double> bias_rad, double heading_every_s = 3.0,
               const EskfConfig& config = matched_config(), double vo_sigma_m = 0.5) {
  static const Flight f = generate(mixed(240.0));
  FilterRun fr(f, seed, config);
  const Eskf& filter = fr.filter;
  RunOptions o;
  o.vo_sigma_m = vo_sigma_m;
  o.sat_every_s = 3.0;
  o.sat_delay_s = 0.5;
  o.heading_every_s = heading_every_s;
  o.ahrs_yaw_bias_rad = bias_rad;
  o.eval_every_s = 4.0;
  HeadingRun out;
  out.r = fr(o);
  out.final_bias_rad = filter.ahrs_yaw_bias_rad();
  out.final_sigma_rad = filter.ahrs_yaw_bias_sigma_rad();
  out.heading_fused = filter.aid(AidKind::kHeading).n_fused;
  return out;
}

// The largest horizontal error at or after t_s.
double worst_after(const RunResult& r, double t_s) {
  double m = 0.0;
  for (size_t k = 0; k < r.epochs.size(); ++k)
    if (r.epochs[k].t_s >= t_s) m = std::max(m, r.horiz_error_m[k]);
  return m;
}

}  // namespace

TEST(EskfHeading, BiasNeesOver50RunsLiesInsideIts95PercentBand) {
  // GIVEN 50 runs whose AHRS bias is drawn from the filter's own model (2 deg, 0.1 deg/sqrt(s))
  const int runs = 50;
  NeesOverRuns nees_b;
  for (int i = 0; i < runs; ++i) nees_b.add(fly(7000 + i, std::nullopt).r, err::kBy.offset, 1);
  // WHEN the run-averaged NEES of the bias is compared with chi2(runs) / runs at each epoch
  const auto b = nees_b.band(1);
  std::printf("[heading] bias NEES (%d runs, %d epochs): mean %.2f (band %.2f-%.2f) inside %d/%d\n", runs, b.epochs,
              b.mean, b.lo, b.hi, b.inside, b.epochs);
  // THEN it is inside the band at nearly every epoch (95 % bands: a few fall out by chance) and on average
  EXPECT_GE(b.inside, 0.85 * b.epochs);
  EXPECT_GT(b.mean, b.lo);
  EXPECT_LT(b.mean, b.hi);
}

TEST(EskfHeading, AFiveDegreeBiasIsLearnedAsWellAsNone) {
  // GIVEN the same flight and noise with an AHRS heading bias of 0 and of 5 deg (2.5 sigma of the prior)
  const HeadingRun none = fly(41, 0.0), five = fly(41, 5.0 * kDeg);
  // (the bias random-walks from its start: the truth is compared at the last epoch)
  const double b_err_none = std::abs(none.r.epochs.back().error(err::kBy.offset));
  const double b_err_five = std::abs(five.r.epochs.back().error(err::kBy.offset));
  std::printf("[heading] bias 0: true %.2f deg at the end, estimate %.2f deg (sigma %.2f), worst position error "
              "after 30 s %.1f m; bias 5 deg: true %.2f, estimate %.2f deg (sigma %.2f), worst %.1f m; heading "
              "fixes fused %u / %u\n",
              none.r.epochs.back().ahrs_yaw_bias_rad / kDeg, none.final_bias_rad / kDeg, none.final_sigma_rad / kDeg,
              worst_after(none.r, 30.0), five.r.epochs.back().ahrs_yaw_bias_rad / kDeg, five.final_bias_rad / kDeg,
              five.final_sigma_rad / kDeg, worst_after(five.r, 30.0), none.heading_fused, five.heading_fused);
  // THEN both biases are learned to within 3 sigma, the sigma is well under the prior's 2 deg...
  EXPECT_LT(b_err_none, 3.0 * none.final_sigma_rad);
  EXPECT_LT(b_err_five, 3.0 * five.final_sigma_rad);
  EXPECT_LT(five.final_sigma_rad, 0.5 * kDeg);
  // ...no heading measurement was refused for the larger bias, and the position is as good
  EXPECT_EQ(five.heading_fused, none.heading_fused);
  EXPECT_LT(worst_after(five.r, 30.0), worst_after(none.r, 30.0) + 2.0);
}

TEST(EskfHeading, ATenDegreeBiasIsReanchoredByAgreeingHeadings) {
  // GIVEN an AHRS 10 deg off (5 sigma of the filter's 2 deg prior: a compass-only heading) and no VO
  // (whose chains between fixes would observe the bias; below): the matcher's first heading is gated out
  const HeadingRun ten = fly(41, 10.0 * kDeg, 3.0, matched_config(), 0.0), none = fly(41, 0.0, 3.0, matched_config(), 0.0);
  EskfConfig no_reanchor = matched_config();
  no_reanchor.heading.reanchor_window_s = -1.0;
  const HeadingRun refused = fly(41, 10.0 * kDeg, 3.0, no_reanchor, 0.0);
  const double b_err = std::abs(ten.r.epochs.back().error(err::kBy.offset));
  const double b_err_refused = std::abs(refused.r.epochs.back().error(err::kBy.offset));
  std::printf("[heading] bias 10 deg: true %.2f, estimate %.2f deg (sigma %.2f), worst position error after 60 s "
              "%.1f m (none: %.1f m); heading fixes fused %u / %u (%u without the re-anchor, its bias error "
              "%.2f deg, sigma %.2f, worst position error after 60 s %.1f m)\n",
              ten.r.epochs.back().ahrs_yaw_bias_rad / kDeg, ten.final_bias_rad / kDeg, ten.final_sigma_rad / kDeg,
              worst_after(ten.r, 60.0), worst_after(none.r, 60.0), ten.heading_fused, none.heading_fused,
              refused.heading_fused, b_err_refused / kDeg, refused.final_sigma_rad / kDeg, worst_after(refused.r, 60.0));
  // THEN the second, agreeing heading re-anchors the split between heading and bias: the bias is
  // learned to within 3 sigma, every later heading is fused and the position ends as good as with none
  EXPECT_LT(b_err, 3.0 * ten.final_sigma_rad);
  EXPECT_LT(ten.final_sigma_rad, 0.5 * kDeg);
  EXPECT_GE(ten.heading_fused + 2, none.heading_fused);
  // (without it the gate keeps refusing the matcher until the position fixes turn the bias slowly:
  // 10 of 78 here)
  EXPECT_LE(refused.heading_fused + 8, ten.heading_fused);
  EXPECT_LT(worst_after(ten.r, 60.0), worst_after(none.r, 60.0) + 2.0);
}

TEST(EskfHeading, VoBetweenFixesObservesTheBiasWithoutTheReanchor) {
  // GIVEN the same 10 deg AHRS error, no heading re-anchor, but VO between the position fixes
  EskfConfig no_reanchor = matched_config();
  no_reanchor.heading.reanchor_window_s = -1.0;
  const HeadingRun vo = fly(41, 10.0 * kDeg, 3.0, no_reanchor), none = fly(41, 0.0);
  const double b_err = std::abs(vo.r.epochs.back().error(err::kBy.offset));
  std::printf("[heading] bias 10 deg with VO, no re-anchor: bias error %.2f deg (sigma %.2f), heading fixes fused %u / %u\n",
              b_err / kDeg, vo.final_sigma_rad / kDeg, vo.heading_fused, none.heading_fused);
  // THEN a VO chain turned by the bias disagrees with the fixes at its ends across track, so the bias
  // is learned before the matcher's headings arrive and none of them is refused
  EXPECT_LT(b_err, 3.0 * vo.final_sigma_rad);
  EXPECT_GE(vo.heading_fused + 2, none.heading_fused);
}

TEST(EskfHeading, WithoutTheMatcherTheBiasKeepsItsPrior) {
  // GIVEN no heading measurements: only position fixes at the ends of VO chains (which turn with
  // the bias) and turns seen by the accelerometers tell the AHRS yaw from its bias
  const HeadingRun h = fly(43, 3.0 * kDeg, 0.0);
  std::printf("[heading] no matcher heading: bias estimate %.2f deg, sigma %.2f deg\n", h.final_bias_rad / kDeg,
              h.final_sigma_rad / kDeg);
  // THEN the filter learns some of it (2 deg prior -> about 0.4 deg) without claiming more, and the
  // truth stays inside 3 sigma
  EXPECT_EQ(h.heading_fused, 0u);
  EXPECT_GT(h.final_sigma_rad, 0.3 * kDeg);
  EXPECT_LT(std::abs(h.r.epochs.back().error(err::kBy.offset)), 3.0 * h.final_sigma_rad);
}

TEST(EskfHeading, WrongAndInvalidHeadingsAreRefused) {
  const Flight f = generate(straight(20.0));
  Eskf filter(matched_config());
  start_at_truth(filter, f);
  for (size_t k = 0; k < 1000; ++k) filter.on_imu(f.imu[k].t_s, f.imu[k].gyro_radps, f.imu[k].accel_mps2);
  // A frame older than the exposure's window (CameraTimeNoise::rate_window_s): fused at once.
  const double t = filter.time_s() - 2.0 * filter.config().camera_time.rate_window_s;
  const double yaw = geo::euler_from_quat(f.at(t).q).yaw;
  const double b0 = filter.ahrs_yaw_bias_rad();
  // A wrong fix's rotation 40 deg off is gated out and changes nothing...
  EXPECT_EQ(filter.fuse_heading(t, yaw + 40.0 * kDeg, 0.5 * kDeg), FusionOutcome::kRejectedGate);
  EXPECT_EQ(filter.ahrs_yaw_bias_rad(), b0);
  // ...and so is a second wrong one that does not agree with the first: no heading re-anchor
  EXPECT_EQ(filter.fuse_heading(t, yaw - 25.0 * kDeg, 0.5 * kDeg), FusionOutcome::kRejectedGate);
  EXPECT_EQ(filter.ahrs_yaw_bias_rad(), b0);
  std::vector<FilterEvent> events;
  filter.poll_events(events);
  for (const auto& e : events) EXPECT_NE(e.type, EventType::kHeadingReanchor);
  // ...NaN, an impossible sigma and a non-finite time are invalid inputs, counted
  const auto dropped = filter.counters().inputs_dropped;
  EXPECT_EQ(filter.fuse_heading(t, std::nan(""), 0.01), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_heading(t, yaw, -1.0), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.fuse_heading(std::nan(""), yaw, 0.01), FusionOutcome::kRejectedInvalid);
  EXPECT_EQ(filter.counters().inputs_dropped, dropped + 3);
  // ...and a good one is fused, its stated sigma raised to the configured floor
  EXPECT_EQ(filter.fuse_heading(t, yaw, 1e-4), FusionOutcome::kFused);
  EXPECT_NEAR(filter.aid(AidKind::kHeading).observation_variance(0), std::pow(filter.config().heading.min_sigma_rad, 2),
              1e-12);
}

TEST(EskfHeading, ARestartStartsFromTheSavedBias) {
  // GIVEN a restart with a saved bias of 3 deg at 0.4 deg sigma
  InitialFix fix;
  fix.position = {46.8, 10.2, 500.0};
  fix.ahrs_yaw_bias_rad = 3.0 * kDeg;
  fix.ahrs_yaw_bias_sigma_rad = 0.4 * kDeg;
  Eskf filter;
  filter.initialize(fix);
  EXPECT_DOUBLE_EQ(filter.ahrs_yaw_bias_rad(), 3.0 * kDeg);
  EXPECT_NEAR(filter.ahrs_yaw_bias_sigma_rad(), 0.4 * kDeg, 1e-12);
  // WHEN the AHRS reports 93 deg, THEN the filter's yaw is 90 deg: the bias is taken out at alignment
  filter.fuse_attitude(0.0, {0.0, 0.0, 93.0 * kDeg});
  EXPECT_NEAR(geo::euler_from_quat(filter.state().q_body_to_ned).yaw, 90.0 * kDeg, 1e-9);
  // ...and its yaw variance holds the bias's as well as the AHRS noise
  const double yaw_var = filter.covariance()(err::kTheta.offset + 2, err::kTheta.offset + 2);
  EXPECT_NEAR(yaw_var, std::pow(0.4 * kDeg, 2) + std::pow(filter.config().attitude.sigma_yaw_rad, 2), 1e-12);
  // A saved bias that is not plausible (NaN, over ~30 deg) is ignored: the default prior is used
  InitialFix bad = fix;
  bad.ahrs_yaw_bias_rad = std::nan("");
  filter.initialize(bad);
  EXPECT_EQ(filter.ahrs_yaw_bias_rad(), 0.0);
  EXPECT_NEAR(filter.ahrs_yaw_bias_sigma_rad(), filter.config().heading_bias.initial_sigma_rad, 1e-12);
}
