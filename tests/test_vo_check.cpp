// VO alone over image sequences, scored against their GPS/truth: the trajectory alignment recovers
// a known similarity; on a simulated flight (autopilot attitude known) VO drifts little per distance;
// on the real Caliterra photo sequence (no attitude: heading chained, unknown height) it tracks
// most frames and its tracked segments drift a few percent of the distance flown.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <numbers>

#include "dataset/dataset.hpp"
#include "replay/vo_check.hpp"
#include "score/trajectory_alignment.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

TEST(TrajectoryAlignment, RecoversAKnownSimilarity) {
  std::vector<Eigen::Vector2d> est, truth;
  const double a = 30.0 * std::numbers::pi / 180.0, s = 2.5;
  const Eigen::Matrix2d r = Eigen::Rotation2Dd(a).toRotationMatrix();
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector2d p(i * 3.0, std::sin(i * 0.5) * 10.0);
    est.push_back(p);
    truth.push_back(s * r * p + Eigen::Vector2d(100, -50));
  }
  const auto fit = score::align_tracks(est, truth, true);
  ASSERT_TRUE(fit.ok);
  EXPECT_NEAR(fit.rotation_deg, 30.0, 1e-9);
  EXPECT_NEAR(fit.scale, 2.5, 1e-9);
  EXPECT_NEAR(fit.rms_m, 0.0, 1e-9);
  EXPECT_LT((fit.apply(est[7]) - truth[7]).norm(), 1e-9);
  // Rigid only: the scale stays 1 and the residual shows the mismatch.
  const auto rigid = score::align_tracks(est, truth, false);
  ASSERT_TRUE(rigid.ok);
  EXPECT_NEAR(rigid.scale, 1.0, 1e-9);
  EXPECT_GT(rigid.rms_m, 10.0);
  // Degenerate input is refused, not divided by zero.
  EXPECT_FALSE(score::align_tracks({est[0], est[0], est[0]}, {truth[0], truth[1], truth[2]}, true).ok);
  EXPECT_FALSE(score::align_tracks(est, {truth[0]}, true).ok);
}

TEST(VoCheck, SimulatedFlightDriftsLittlePerDistance) {
  const fs::path dir = fs::temp_directory_path() / ("orthonav_vo_check_" + std::to_string(::getpid()));
  sim::SimConfig cfg;
  cfg.map_path = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  cfg.seed = 3;
  cfg.duration_s = 60.0;
  cfg.altitude_agl_m = 400.0;
  cfg.ground_elevation_m = 1650.0;
  cfg.image_width_px = 640;
  cfg.image_height_px = 480;
  cfg.out_dir = dir;
  sim::simulate(cfg);
  const dataset::Dataset ds = dataset::load_dataset(dir);
  const auto r = replay::check_vo(ds, dataset::load_truth(dir));
  std::printf("simulated: %d frames, %d valid, path %.0f m, after rigid alignment ATE %.1f m, final %.1f m = %.2f %%; "
              "anchored only: final %.1f m = %.2f %% of distance\n",
              r.frames, r.valid, r.path_length_m, r.ate_rms_m, r.final_error_m, r.drift_percent,
              r.anchored_final_error_m, r.anchored_drift_percent);
  EXPECT_FALSE(r.heading_chained);
  EXPECT_GE(r.valid, r.frames - 2);
  EXPECT_GT(r.path_length_m, 1000.0);
  EXPECT_LT(r.drift_percent, 1.0);           // shape: the rigid fit removes the constant heading offset
  EXPECT_LT(r.anchored_drift_percent, 6.0);  // with it: a 1-3 deg AHRS heading offset is 2-5 % cross-track
  fs::remove_all(dir);
}

TEST(VoCheck, RealGeotaggedPhotoSequence) {
  const fs::path dir = fs::path(ORTHONAV_SHARED_DIR) / "data/caliterra_rgb_sequence/images";
  const dataset::Dataset ds = dataset::load_dataset(dir);
  replay::VoCheckOptions o;
  o.first_height_agl_m = 40.0;  // not documented; the similarity fit absorbs the scale
  const auto r = replay::check_vo(ds, dataset::load_truth(dir), o);
  std::printf("caliterra: %d frames, %d valid, %d segments over %.0f m, segment end error %.1f %% of distance, "
              "whole track after alignment %.1f %%\n",
              r.frames, r.valid, r.segments, r.segment_length_m, r.segment_drift_percent, r.drift_percent);
  EXPECT_TRUE(r.heading_chained);
  EXPECT_EQ(r.frames, 75);
  EXPECT_GE(r.valid, 70);                 // measured 74 of 74 pairs (53 with LK alone)
  EXPECT_GT(r.segment_length_m, 700.0);   // measured one segment, the whole 744 m
  EXPECT_LT(r.drift_percent, 3.0);        // measured 1.2 % (consumer GPS noise alone is ~5 m per fix)
  EXPECT_LT(r.segment_drift_percent, 3.0);
}
