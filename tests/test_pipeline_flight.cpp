// The whole pipeline in closed loop on a simulated flight (issue #5 targets, small scale): a
// seasonally changed camera over the bundled Ftan orthophoto with 90/180-degree turns and two
// cloud-covered spans, replayed through IMU + VO + satellite matching + ESKF and scored against
// truth the estimator never sees.
#include <gtest/gtest.h>

#include <filesystem>

#include <cmath>

#include "dataset/dataset.hpp"
#include "maps/tiled_map.hpp"
#include "pipeline/nav_pipeline.hpp"
#include "replay/replay.hpp"
#include "score/score.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

namespace {

// A seasonally changed camera over the bundled Ftan orthophoto along the demo route, at 640x480.
sim::SimConfig ftan_flight(uint64_t seed, double duration_s, const fs::path& out_dir) {
  sim::SimConfig cfg;
  cfg.map_path = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  cfg.route_file = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";
  cfg.seed = seed;
  cfg.duration_s = duration_s;
  cfg.altitude_agl_m = 400.0;
  cfg.ground_elevation_m = 1650.0;
  cfg.image_width_px = 640;
  cfg.image_height_px = 480;
  cfg.season_strength = 1.0;
  cfg.out_dir = out_dir;
  return cfg;
}

}  // namespace

TEST(PipelineFlight, ReanchorsAfterEveryBlankSpanAndStaysWithin20m) {
  const fs::path dir = fs::temp_directory_path() / ("orthonav_pipeline_flight_" + std::to_string(::getpid()));
  sim::SimConfig cfg = ftan_flight(17, 100.0, dir / "dataset");
  cfg.blank_spans_s = {{30.0, 40.0}, {65.0, 75.0}};
  sim::simulate(cfg);

  const replay::ReplayReport r = replay::replay_dataset(dir / "dataset", dir / "report", {});
  ASSERT_TRUE(r.has_truth);
  ASSERT_TRUE(r.fixes.has_value());
  const auto& s = r.score;
  const auto& f = *r.fixes;
  std::printf("[pipeline] %d frames, coverage %.1f %%, within 10/20/50 m %.1f/%.1f/%.1f %%, median %.1f m, max %.1f m, "
              "calib %.0f/%.0f %%; fixes %d of %d tried (%d false), searches %d re-anchored %d (max %.1f s)\n",
              s.frames, 100 * s.coverage, 100 * s.within_10m, 100 * s.within_20m, 100 * s.within_50m, s.median_m, s.max_m,
              100 * s.calib_1x, 100 * s.calib_2x, f.fixes, f.matches_tried, f.false_fixes, f.searches, f.reanchored,
              f.reanchor_max_s);
  EXPECT_EQ(s.coverage, 1.0);           // every frame estimated
  EXPECT_GE(s.within_20m, 0.95);        // issue target
  EXPECT_LE(s.median_m, 5.0);           // issue target
  EXPECT_EQ(f.false_fixes, 0);          // no accepted (or produced) fix more than 30 m off
  EXPECT_GE(f.searches, 2);             // both cloud spans started a search...
  EXPECT_EQ(f.reanchored, f.searches);  // ...and every search ended in a fix
  EXPECT_GE(s.calib_2x, 0.85);          // the reported accuracy is not wildly optimistic
  // Cheap failure: keyframes into cloud fail without matching, and the matcher's work stays inside
  // its budget (burst + rate x flight time) while it searches.
  std::printf("[pipeline] cheap failure: %ld keyframes rejected for lack of texture, %ld put off by the budget, "
              "%ld searches capped\n", f.texture_rejected, f.budget_deferred, f.budget_capped);
  EXPECT_GT(f.texture_rejected, 5);
  const pipeline::PipelineConfig defaults;
  EXPECT_LE(f.matches_tried, defaults.match_budget.burst + defaults.match_budget.requests_per_s * cfg.duration_s);
  fs::remove_all(dir);
}

namespace {

struct BiasFlight {
  score::Score score;
  replay::FixSummary fixes;
  double heading_offset_deg = 0.0;
  double true_bias_deg = 0.0;
};

// The same 90 s flight with the autopilot's heading off by `bias_deg` at start (its slow wander on top).
BiasFlight fly_with_ahrs_bias(double bias_deg) {
  const fs::path dir = fs::temp_directory_path() /
                       ("orthonav_bias_flight_" + std::to_string(::getpid()) + "_" + std::to_string(int(bias_deg)));
  sim::SimConfig cfg = ftan_flight(29, 90.0, dir / "dataset");
  cfg.blank_spans_s = {{40.0, 50.0}};
  cfg.ahrs_yaw_bias_deg = bias_deg;
  sim::simulate(cfg);
  const dataset::Dataset ds = dataset::load_dataset(dir / "dataset");
  auto nav = replay::make_pipeline(ds, maps::open_tiled_map(ds.map_path().string()));
  const replay::RunResult run = replay::run(ds, *nav);
  BiasFlight out;
  out.heading_offset_deg = nav->heading_offset_rad() * 180.0 / 3.14159265358979323846;
  // Truth only now, after the pipeline is done: the autopilot's yaw minus the true yaw at the end.
  const auto truth = dataset::load_truth(dir / "dataset");
  out.score = score::compute_score(run.estimates, truth, run.timings);
  const auto& last = ds.frames.back();
  const auto& t = truth.back();
  out.true_bias_deg = std::remainder(*last.yaw_deg - *t.yaw_deg, 360.0);
  int searches = 0, reanchored = 0;
  for (const auto& s : nav->searches()) searches++, reanchored += !std::isnan(s.reanchored_s);
  out.fixes.searches = searches;
  out.fixes.reanchored = reanchored;
  out.fixes.fixes = static_cast<int>(nav->stats().matches_ok);
  fs::remove_all(dir);
  return out;
}

// The unbiased flight both bias tests compare with, flown once.
const BiasFlight& unbiased_flight() {
  static const BiasFlight none = fly_with_ahrs_bias(0.0);
  return none;
}

}  // namespace

TEST(PipelineFlight, AFiveDegreeAutopilotHeadingBiasReanchorsAsWellAsNone) {
  // GIVEN the same flight with an autopilot heading bias of 0 and of 5 deg
  const BiasFlight& none = unbiased_flight();
  const BiasFlight five = fly_with_ahrs_bias(5.0);
  for (const auto* f : {&none, &five})
    std::printf("[bias] true bias at the end %.2f deg, estimated %.2f deg; within 20 m %.1f %%, median %.1f m, max "
                "%.1f m; fixes %d, searches %d re-anchored %d\n",
                f->true_bias_deg, f->heading_offset_deg, 100 * f->score.within_20m, f->score.median_m, f->score.max_m,
                f->fixes.fixes, f->fixes.searches, f->fixes.reanchored);
  // THEN the filter learns the bias from the matcher's headings...
  EXPECT_NEAR(five.heading_offset_deg, five.true_bias_deg, 1.0);
  EXPECT_NEAR(none.heading_offset_deg, none.true_bias_deg, 1.0);
  // ...and the biased flight re-anchors after the cloud span and holds its accuracy as the unbiased one does
  EXPECT_EQ(five.fixes.reanchored, five.fixes.searches);
  EXPECT_GE(five.fixes.searches, 1);
  EXPECT_GE(five.score.within_20m, none.score.within_20m - 0.02);
  EXPECT_LE(five.score.median_m, none.score.median_m + 1.0);
  EXPECT_GE(five.fixes.fixes, 0.8 * none.fixes.fixes);
}

TEST(PipelineFlight, ATwelveDegreeHeadingErrorIsFoundByTheSearchsHeadingSweep) {
  // GIVEN an autopilot heading 12 deg off (6 sigma of the filter's prior: a compass-only heading),
  // beyond the matcher's normal +-3 deg sweep
  const BiasFlight& none = unbiased_flight();
  const BiasFlight twelve = fly_with_ahrs_bias(12.0);
  std::printf("[bias] 12 deg: true bias at the end %.2f deg, estimated %.2f deg; within 20 m %.1f %%, median %.1f m, "
              "max %.1f m; fixes %d, searches %d re-anchored %d (none: %.1f %%, median %.1f m)\n",
              twelve.true_bias_deg, twelve.heading_offset_deg, 100 * twelve.score.within_20m, twelve.score.median_m,
              twelve.score.max_m, twelve.fixes.fixes, twelve.fixes.searches, twelve.fixes.reanchored,
              100 * none.score.within_20m, none.score.median_m);
  // THEN the search's wide sweep finds the map, the agreeing headings re-anchor the bias, and the
  // flight holds nearly the accuracy of the unbiased one
  EXPECT_NEAR(twelve.heading_offset_deg, twelve.true_bias_deg, 1.5);
  EXPECT_EQ(twelve.fixes.reanchored, twelve.fixes.searches);
  EXPECT_GE(twelve.score.within_20m, none.score.within_20m - 0.05);
  EXPECT_LE(twelve.score.median_m, none.score.median_m + 2.0);
}

namespace {

// VO alone (no map) on a 60 s flight 800 m above Ftan: the error the estimate gathers.
score::Score fly_vo_only(bool filter_tilt) {
  const fs::path dir = fs::temp_directory_path() /
                       ("orthonav_tilt_flight_" + std::to_string(::getpid()) + "_" + std::to_string(int(filter_tilt)));
  sim::SimConfig cfg = ftan_flight(31, 60.0, dir / "dataset");
  cfg.altitude_agl_m = 800.0;
  sim::simulate(cfg);
  const dataset::Dataset ds = dataset::load_dataset(dir / "dataset");
  pipeline::PipelineConfig pc;
  pc.camera = ds.flight.camera;
  pc.ground_elevation_m = ds.flight.ground_elevation_m;
  pc.filter_tilt = filter_tilt;
  pipeline::NavPipeline nav(pc, nullptr);
  const replay::RunResult run = replay::run(ds, nav);
  const score::Score s = score::compute_score(run.estimates, dataset::load_truth(dir / "dataset"), run.timings);
  fs::remove_all(dir);
  return s;
}

}  // namespace

TEST(PipelineFlight, TheFiltersTiltKeepsVoSteadierThanOneAhrsSample) {
  // GIVEN the autopilot's roll and pitch with 0.3 deg of noise per sample (the simulator's), 800 m up,
  // where that moves the ground under the camera by 4 m, and VO the only aid
  const score::Score ahrs = fly_vo_only(false), filter = fly_vo_only(true);
  for (const auto* s : {&ahrs, &filter})
    std::printf("[tilt] %s: median %.1f m, max %.1f m, calib %.0f / %.0f %%\n", s == &ahrs ? "AHRS sample" : "filter's",
                s->median_m, s->max_m, 100 * s->calib_1x, 100 * s->calib_2x);
  // THEN VO on the filter's tilt (the AHRS fused with the gyros) drifts less, and says so honestly
  EXPECT_LT(filter.max_m, 0.8 * ahrs.max_m);
  EXPECT_GE(filter.calib_2x, 0.85);
}

TEST(PipelineFlight, AFastFixCountsAsFusedOnlyOnceTheFiltersGateHasTakenIt) {
  // GIVEN fixes that reach the filter 30 ms after their frame (a fast matcher), before the IMU has
  // passed the exposure they wait for, and a gate tightened to pass only 5 % of consistent fixes
  // so that many of them are refused when the filter decides
  const fs::path dir = fs::temp_directory_path() / ("orthonav_fast_fix_" + std::to_string(::getpid()));
  sim::SimConfig cfg = ftan_flight(23, 40.0, dir / "dataset");
  sim::simulate(cfg);
  const dataset::Dataset ds = dataset::load_dataset(dir / "dataset");
  pipeline::PipelineConfig pc;
  pc.camera = ds.flight.camera;
  pc.ground_elevation_m = ds.flight.ground_elevation_m;
  pc.match_latency_s = 0.03;
  ASSERT_LT(pc.match_latency_s, pc.eskf.camera_time.rate_window_s);
  pc.eskf.sat.aid.gate_probability = 0.05;
  pipeline::NavPipeline nav(pc, maps::open_tiled_map(ds.map_path().string()));
  replay::run(ds, nav);
  const auto& st = nav.stats();
  const auto& sat = nav.filter().filter().aid(estimation::eskf::AidKind::kSatellite);
  long attempts_fused = 0, rejected_events = 0;
  for (const auto& a : nav.match_attempts()) attempts_fused += a.fused;
  for (const auto& e : nav.take_events()) rejected_events += e.kind == pipeline::PipelineEvent::Kind::kFixRejected;
  std::printf("[fast fix] %ld fixes: the pipeline counts %ld fused, %ld rejected; the filter fused (or reset on) %u, "
              "gated out %u, other %u; VO %ld valid, %ld fused, %ld rejected\n",
              st.matches_ok, st.fixes_fused, st.fixes_rejected, sat.n_fused, sat.n_rejected_gate, sat.n_rejected_other,
              st.vo_valid, st.vo_fused, st.vo_rejected);
  // THEN the gate refused some of them, and the pipeline counts as fused exactly what the filter fused
  EXPECT_GE(st.fixes_rejected, 3);
  EXPECT_GE(st.fixes_fused, 1);
  EXPECT_EQ(st.fixes_fused, static_cast<long>(sat.n_fused));
  EXPECT_EQ(attempts_fused, st.fixes_fused);
  // ...reports every refusal to the operator, and has an outcome for every fix but the one still waiting at the end
  EXPECT_EQ(rejected_events, st.fixes_rejected);
  EXPECT_GE(st.fixes_fused + st.fixes_rejected, st.matches_ok - 1);
  EXPECT_LE(st.fixes_rejected, static_cast<long>(sat.n_rejected_gate + sat.n_rejected_other));
  // ...and VO's count is the filter's decision too
  EXPECT_GE(st.vo_fused + st.vo_rejected, st.vo_valid - 1);
  EXPECT_GT(static_cast<double>(st.vo_fused), 0.8 * static_cast<double>(st.vo_valid));
  fs::remove_all(dir);
}

TEST(PipelineAttitude, AFrameGetsTheAttitudeAtItsOwnTime) {
  using pipeline::AttitudeSample;
  using pipeline::TiltAt;
  constexpr double kDeg = 3.14159265358979323846 / 180.0;
  std::deque<AttitudeSample> s;
  EXPECT_FALSE(pipeline::attitude_at(s, 1.0).has_value());
  // GIVEN two samples 20 ms apart, the heading crossing south, each with the filter's tilt
  s.push_back({{10.00, 0.00, 0.010, 179.0 * kDeg}, TiltAt{0.001, 0.011, 0.002}});
  s.push_back({{10.02, 0.02, 0.012, -179.0 * kDeg}, TiltAt{0.021, 0.013, 0.003}});
  // WHEN a frame is stamped between them, THEN each angle is interpolated, yaw the short way round,
  // and the filter's tilt too (its sigma the larger)
  const auto mid = pipeline::attitude_at(s, 10.01);
  ASSERT_TRUE(mid && mid->tilt);
  EXPECT_DOUBLE_EQ(mid->att.t_s, 10.01);
  EXPECT_NEAR(mid->att.roll_rad, 0.01, 1e-12);
  EXPECT_NEAR(mid->att.pitch_rad, 0.011, 1e-12);
  EXPECT_NEAR(std::abs(mid->att.yaw_rad), 180.0 * kDeg, 1e-9);
  EXPECT_NEAR(mid->tilt->roll_rad, 0.011, 1e-12);
  EXPECT_DOUBLE_EQ(mid->tilt->sigma_rad, 0.003);
  const auto quarter = pipeline::attitude_at(s, 10.005);
  EXPECT_NEAR(quarter->att.yaw_rad, 179.5 * kDeg, 1e-9);
  // ...a frame at a sample's own stamp (replay) gets that sample as it is, a frame after the last
  // the last, a frame before the first the first
  EXPECT_DOUBLE_EQ(pipeline::attitude_at(s, 10.02)->att.roll_rad, 0.02);
  EXPECT_DOUBLE_EQ(pipeline::attitude_at(s, 10.5)->att.t_s, 10.02);
  EXPECT_DOUBLE_EQ(pipeline::attitude_at(s, 9.0)->att.t_s, 10.00);
  // ...with the filter's tilt at one of the two only, the AHRS's alone
  s.back().tilt.reset();
  EXPECT_FALSE(pipeline::attitude_at(s, 10.01)->tilt.has_value());
  // ...and across a gap of more than 0.2 s (a lost link) the sample before it, not a blend
  s.push_back({{10.5, 0.3, 0.0, 0.0}, std::nullopt});
  EXPECT_DOUBLE_EQ(pipeline::attitude_at(s, 10.3)->att.t_s, 10.02);
}
