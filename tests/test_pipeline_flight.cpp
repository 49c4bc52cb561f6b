// The whole pipeline in closed loop on a simulated flight (issue #5 targets, small scale): a
// seasonally changed camera over the bundled Ftan orthophoto with 90/180-degree turns and two
// cloud-covered spans, replayed through IMU + VO + satellite matching + ESKF and scored against
// truth the estimator never sees.
#include <gtest/gtest.h>

#include <filesystem>

#include "replay/replay.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

TEST(PipelineFlight, ReanchorsAfterEveryBlankSpanAndStaysWithin20m) {
  const fs::path dir = fs::temp_directory_path() / ("orthonav_pipeline_flight_" + std::to_string(::getpid()));
  sim::SimConfig cfg;
  cfg.map_path = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  cfg.route_file = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";
  cfg.seed = 17;
  cfg.duration_s = 100.0;
  cfg.altitude_agl_m = 400.0;
  cfg.ground_elevation_m = 1650.0;
  cfg.image_width_px = 640;
  cfg.image_height_px = 480;
  cfg.season_strength = 1.0;
  cfg.blank_spans_s = {{30.0, 40.0}, {65.0, 75.0}};
  cfg.out_dir = dir / "dataset";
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
  fs::remove_all(dir);
}
