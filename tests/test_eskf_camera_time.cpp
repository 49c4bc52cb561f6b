// The camera's time offset as an ESKF state: a frame exposed t_cam after its stamp, placed with the
// attitude at the stamp, shows its nadir where the matcher and VO find it t_cam later (the test world
// computes their similarity fits exactly, eskf_test_support.hpp). A steady turn looks the same a little
// later; a roll into or out of one does not, nor the heading in a turn. Over seeded runs the filter learns
// the offset beside a mount tilt, its NEES stays in band, and the position is better than with the offset
// taken as zero.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "eskf_test_support.hpp"
#include "estimation/chi_square.hpp"

using namespace eskf_test;

namespace {

constexpr double kHeightM = 800.0;  // the NAIP evaluation flights' height above ground

struct TimeRun {
  RunResult r;
  double t_cam_s = 0.0, t_cam_sigma_s = 0.0;
  Eigen::Vector2d tilt = Eigen::Vector2d::Zero(), tilt_sigma = Eigen::Vector2d::Zero();
};

// A 120 s flight with a 90 and a 180 deg turn, climbs and descents, in wind: VO every frame, a satellite
// fix every 3 s (3 m per axis, 0.5 s late) and a matcher heading with each, all from a camera 800 m above
// the ground, tilted by tilt_true and exposed t_cam_true after each frame's stamp. The climbs begin as
// steps of pitch rate and the turns as steps of roll rate: a step inside [t, t + t_cam] turns the camera
// before the frame is exposed, which the stamp's rate does not show (up to L dq t_cam, 1.4 m at
// 0.03 rad/s and 60 ms).
TimeRun fly(uint64_t seed, double t_cam_true, const Eigen::Vector2d& tilt_true, const EskfConfig& config) {
  static const Flight f = generate(mixed(120.0));
  FilterRun fr(f, seed, config);
  RunOptions o = vo_and_fixes_from_height(kHeightM);
  o.vo_camera_height_m = kHeightM;
  o.camera_tilt_rad = tilt_true;
  o.camera_time_offset_s = t_cam_true;
  o.heading_every_s = 3.0;
  TimeRun out;
  out.r = fr(o);
  out.t_cam_s = fr.filter.camera_time_offset_s();
  out.t_cam_sigma_s = fr.filter.camera_time_offset_sigma_s();
  out.tilt = fr.filter.camera_tilt_rad();
  out.tilt_sigma = fr.filter.camera_tilt_sigma_rad();
  return out;
}

// VO's model with the tilt's shift through turns (the world's VO comes from the tilted camera).
EskfConfig with_vo_tilt(EskfConfig c) {
  c.vo_camera_tilt = true;
  return c;
}

// Session 17's model: the body rate at the stamp (smoothed), the measurement fused at once.
EskfConfig stamp_rate(EskfConfig c) {
  c.camera_time.rate_window_s = 0.0;
  return c;
}

EskfConfig offset_pinned() {
  EskfConfig c = matched_config();
  c.camera_time.initial_sigma_s = 0.0;  // the camera config's offset believed exact
  c.camera_time.random_walk_s_per_rts = 0.0;
  return c;
}

}  // namespace

TEST(EskfCameraTime, ALateCameraIsLearnedBesideAPitchedMount) {
  // GIVEN a camera exposed 60 ms after its stamps (1.2 sigma of the datasheet's prior) and pitched up
  // 0.5 deg off its mount: on straight legs both put the fixes ahead (1.5 m and 7 m); rolling into and out
  // of the turns (up to 4 deg/s) the offset moves the nadir up to 3 m across the track
  const double t_true = 0.060;
  const Eigen::Vector2d tilt_true(0.0, 0.5 * kDeg);
  constexpr int kRuns = 4;
  int inside = 0, tilt_inside = 0;
  double rms_learned = 0.0, rms_pinned = 0.0, error_window_s = 0.0, error_stamp_s = 0.0;
  for (int run = 0; run < kRuns; ++run) {
    const TimeRun learned = fly(400 + run, t_true, tilt_true, with_vo_tilt(matched_config()));
    const TimeRun pinned = fly(400 + run, t_true, tilt_true, with_vo_tilt(offset_pinned()));
    const TimeRun stamp = fly(400 + run, t_true, tilt_true, with_vo_tilt(stamp_rate(matched_config())));
    inside += std::abs(learned.t_cam_s - t_true) < 2.5 * learned.t_cam_sigma_s;
    error_window_s += std::abs(learned.t_cam_s - t_true) / kRuns;
    error_stamp_s += std::abs(stamp.t_cam_s - t_true) / kRuns;
    std::printf("[camera time] run %d: with the stamp's rate %.1f +- %.1f ms\n", run, 1e3 * stamp.t_cam_s,
                1e3 * stamp.t_cam_sigma_s);
    tilt_inside += std::abs(learned.tilt.y() - tilt_true.y()) < 3.0 * learned.tilt_sigma.y();
    const double a = rms_error_after(learned.r, 60.0), b = rms_error_after(pinned.r, 60.0);
    rms_learned += a / kRuns, rms_pinned += b / kRuns;
    std::printf("[camera time] run %d: offset %.1f +- %.1f ms (true %.0f); pitch tilt %.2f +- %.2f deg (offset pinned: "
                "%.2f; true %.2f); position RMS after 60 s %.2f m (pinned %.2f m)\n",
                run, 1e3 * learned.t_cam_s, 1e3 * learned.t_cam_sigma_s, 1e3 * t_true, learned.tilt.y() / kDeg,
                learned.tilt_sigma.y() / kDeg, pinned.tilt.y() / kDeg, tilt_true.y() / kDeg, a, b);
  }
  std::printf("[camera time] over %d runs: position RMS %.2f m learned, %.2f m pinned; mean offset error %.1f ms "
              "(the stamp's rate: %.1f ms)\n",
              kRuns, rms_learned, rms_pinned, 1e3 * error_window_s, 1e3 * error_stamp_s);
  // THEN the offset is learned to within 2.5 sigma in every run (measured: 49-65 +- 5.8 ms; it is weakly
  // observable: a steady turn does not show it)...
  EXPECT_EQ(inside, kRuns);
  // ...where the stamp's rate learns it short (measured 33-47 ms: mean error 19.8 ms against 6.1)...
  EXPECT_LT(error_window_s, error_stamp_s);
  // ...the pitch tilt to within 3 sigma of the mount's (measured 0.27-0.49 +- 0.16 deg; with the offset pinned
  // at zero it takes the offset's lean, 0.60-0.80)...
  EXPECT_EQ(tilt_inside, kRuns);
  // ...and the position is better than with the offset taken as zero (measured: 3.6 m against 4.4 m)
  EXPECT_LT(rms_learned, rms_pinned);
}

TEST(EskfCameraTime, NeesOfTheOffsetIsInsideItsBand) {
  // GIVEN 60 runs whose camera offset is held (the filter told so: no random walk), the mount exact,
  // and the offsets spread over the filter's own prior by its quantiles, alternately late and early
  // (a random draw of 60 misses the prior's mean square by 20 % or more one time in ten: seed 17's
  // drew 1.66 sigma^2, and the NEES of the first, unobserved seconds is that draw)
  constexpr int kRuns = 60;
  EskfConfig cfg = matched_config();
  cfg.camera_time.random_walk_s_per_rts = 0.0;
  NeesOverRuns nees_t;
  for (int run = 0; run < kRuns; ++run) {
    const double z = std::sqrt(chi2_quantile(1, (run / 2 + 0.5) / (kRuns / 2)));
    const double t_true = (run % 2 ? -1.0 : 1.0) * z * cfg.camera_time.initial_sigma_s;
    nees_t.add(fly(500 + run, t_true, Eigen::Vector2d::Zero(), cfg).r, err::kTc.offset, err::kTc.size);
  }
  // THEN the NEES (1 dof) averaged over runs and epochs lies inside the chi-square 95 % band, and so
  // does the run average at most epochs (neighbouring epochs are correlated). Measured: mean 1.15 (band
  // 0.67-1.39), inside at 58 of 60 epochs (the stamp's rate: 1.70, 20 of 60); the 75 % per-epoch threshold
  // was set in session 16, at 47 of 60.
  const auto b = nees_t.band(err::kTc.size);
  std::printf("[camera time] NEES (%d runs, %d epochs): mean %.2f (band %.2f-%.2f) inside %d/%d\n", kRuns, b.epochs,
              b.mean, b.lo, b.hi, b.inside, b.epochs);
  EXPECT_GT(b.mean, b.lo);
  EXPECT_LT(b.mean, b.hi);
  EXPECT_GE(b.inside, 0.75 * b.epochs);
}

TEST(EskfCameraTime, ARestartStartsFromTheSavedOffset) {
  // GIVEN a restart with a saved offset of 41 ms at 4 ms sigma (S3: the service's state file)
  InitialFix fix;
  fix.position = {46.8, 10.2, 500.0};
  fix.camera_time_offset_s = 0.041;
  fix.camera_time_offset_sigma_s = 0.004;
  Eskf filter(matched_config());
  filter.initialize(fix);
  // THEN the filter starts from it
  EXPECT_DOUBLE_EQ(filter.camera_time_offset_s(), 0.041);
  EXPECT_NEAR(filter.camera_time_offset_sigma_s(), 0.004, 1e-12);
  // ...a saved sigma above the prior's is not taken (a saved value is no worse a prior than none)
  InitialFix loose = fix;
  loose.camera_time_offset_sigma_s = 1.0;
  filter.initialize(loose);
  EXPECT_NEAR(filter.camera_time_offset_sigma_s(), filter.config().camera_time.initial_sigma_s, 1e-12);
  // ...an implausible one (NaN, half a second or more) is ignored: the prior is used
  for (const double bad : {std::nan(""), 0.5, -2.0}) {
    InitialFix b = fix;
    b.camera_time_offset_s = bad;
    filter.initialize(b);
    EXPECT_EQ(filter.camera_time_offset_s(), 0.0);
    EXPECT_NEAR(filter.camera_time_offset_sigma_s(), filter.config().camera_time.initial_sigma_s, 1e-12);
  }
  // ...and a filter told the offset is exact (initial sigma 0) keeps it pinned at the camera config's
  Eskf pinned(offset_pinned());
  pinned.initialize(fix);
  EXPECT_EQ(pinned.camera_time_offset_s(), 0.0);
  EXPECT_EQ(pinned.camera_time_offset_sigma_s(), 0.0);
}
