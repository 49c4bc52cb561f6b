// Nadir visual odometry against truth on synthetic flights rendered from the bundled Ftan orthophoto
// (flat ground, lens distortion, banked turns, attitude/height noise), graceful degradation on
// low-texture and blank frames, bad input, relief inside the frame. Also the camera geometry it rests on.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <functional>
#include <random>

#include "geo/geo.hpp"
#include "maps/geo_raster.hpp"
#include "sim/sensor.hpp"
#include "vision/camera_geometry.hpp"
#include "vision/synthetic_view.hpp"
#include "vision/visual_odometry.hpp"
#include "vision_test_support.hpp"

using namespace orthonav;
using namespace orthonav::vision;

namespace {

const maps::GeoRaster& ftan() { return vision::vtest::ftan_map(); }

geo::CameraModel vo_camera() {
  geo::CameraModel c = vtest::test_camera(1280, 720, 1100.0);
  c.distortion = {-0.08, 0.02, 0.0005, -0.0003, 0.0};
  return c;
}

struct FlightStats {
  int pairs = 0, valid = 0, lost = 0;
  double rms_m = 0, max_m = 0, drift_m = 0, distance_m = 0, within_3sigma = 0;
};

// Flies straight, turns (banked, rate turn_dps) in the middle third, straight again; returns VO vs truth.
FlightStats fly(double h_m, double speed_mps, double turn_dps, int frames, std::uint32_t seed,
                const std::function<void(int, cv::Mat&)>& corrupt = {}) {
  const auto cam = vo_camera();
  VisualOdometry vo(cam);
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0, 1);
  geo::LatLon p = geo::destination(ftan().bounds().center(), 225.0, 500.0);
  double heading = 40.0;
  const double dt = 1.0 / 3.0;
  FlightStats s;
  Eigen::Vector2d sum_err = Eigen::Vector2d::Zero();
  double err2 = 0;
  geo::LatLon prev = p;
  for (int i = 0; i < frames; ++i) {
    const double rate = (i > frames / 3 && i < 2 * frames / 3) ? turn_dps : 0.0;
    const double bank = std::atan(speed_mps * geo::deg2rad(rate) / 9.81);
    const geo::EulerRad att{bank, geo::deg2rad(2.0), geo::deg2rad(heading)};
    cv::Mat img = render_view(ftan(), cam, {p, att, h_m});
    if (corrupt) corrupt(i, img);
    // Autopilot attitude: 0.1 deg roll/pitch noise, 0.2 deg yaw noise; baro-derived height 1 % off.
    const VoFrame f{i * dt, img,
                    {att.roll + geo::deg2rad(0.1 * n01(rng)), att.pitch + geo::deg2rad(0.1 * n01(rng)),
                     att.yaw + geo::deg2rad(0.2 * n01(rng))},
                    h_m * 1.01};
    const VoResult r = vo.process(f);
    if (i > 0) {
      ++s.pairs;
      const geo::LocalFrame lf({prev.lat_deg, prev.lon_deg, 0.0});
      const Eigen::Vector3d ned = lf.to_ned({p.lat_deg, p.lon_deg, 0.0});
      const Eigen::Vector2d truth(ned.x(), ned.y());
      s.distance_m += truth.norm();
      s.lost += r.tracking_lost;
      EXPECT_EQ(r.t0_s, (i - 1) * dt);
      EXPECT_EQ(r.t1_s, i * dt);
      if (r.valid) {
        ++s.valid;
        const Eigen::Vector2d e = r.displacement_ne_m - truth;
        err2 += e.squaredNorm();
        s.max_m = std::max(s.max_m, e.norm());
        sum_err += e;
        const double md2 = e.transpose() * r.cov_ne_m2.inverse() * e;
        s.within_3sigma += md2 <= 9.0;
      } else {
        sum_err += -truth;  // a missing displacement is dead-reckoned as zero here (worst case)
      }
    }
    prev = p;
    p = geo::destination(p, heading + 0.5 * rate * dt, speed_mps * dt);
    heading += rate * dt;
  }
  s.rms_m = s.valid ? std::sqrt(err2 / s.valid) : 0;
  s.drift_m = sum_err.norm();
  std::printf("[vision] VO h=%.0f m v=%.0f m/s turn=%.0f deg/s: %d/%d valid, %d lost, rms %.2f m, max %.2f m, "
              "drift %.2f m over %.0f m (%.2f %%), %d/%d within 3 sigma\n",
              h_m, speed_mps, turn_dps, s.valid, s.pairs, s.lost, s.rms_m, s.max_m, s.drift_m, s.distance_m,
              100 * s.drift_m / std::max(1.0, s.distance_m), int(s.within_3sigma), s.valid);
  return s;
}

}  // namespace

TEST(GroundProjector, PixelGroundRoundTripWithDistortionAndTilt) {
  const auto cam = vo_camera();
  const GroundProjector p(cam, {geo::deg2rad(12.0), geo::deg2rad(-5.0), geo::deg2rad(130.0)}, 400.0);
  ASSERT_TRUE(p.valid());
  EXPECT_NEAR(p.nadir_gsd_m(), 400.0 / 1100.0, 1e-9);
  for (double u : {10.0, 300.0, 640.0, 1200.0})
    for (double v : {5.0, 360.0, 700.0}) {
      const auto g = p.pixel_to_ground_en_m({u, v});
      ASSERT_TRUE(g);
      const auto back = p.ground_en_to_pixel(*g);
      ASSERT_TRUE(back);
      EXPECT_NEAR(back->x, u, 0.02);
      EXPECT_NEAR(back->y, v, 0.02);
    }
  // Level flight heading north: image up is north, image right is east.
  const GroundProjector level(vtest::test_camera(), {0, 0, 0}, 500.0);
  const auto up = level.pixel_to_ground_en_m({479.5, 0.0});
  const auto right = level.pixel_to_ground_en_m({959.0, 359.5});
  ASSERT_TRUE(up && right);
  EXPECT_GT(up->y(), 100.0);
  EXPECT_NEAR(up->x(), 0.0, 1e-6);
  EXPECT_GT(right->x(), 100.0);
  // Rolled right 10 deg (right wing down) the belly, and the optical axis, face left: the ground
  // under the axis lies h*tan(10 deg) west when heading north.
  const GroundProjector rolled(vtest::test_camera(), {geo::deg2rad(10.0), 0, 0}, 500.0);
  const auto axis = rolled.pixel_to_ground_en_m({479.5, 359.5});
  ASSERT_TRUE(axis);
  EXPECT_NEAR(axis->x(), -500.0 * std::tan(geo::deg2rad(10.0)), 1e-6);
  // Bad inputs are flagged, not thrown.
  EXPECT_FALSE(GroundProjector(cam, {0, 0, 0}, -3.0).valid());
  EXPECT_FALSE(GroundProjector(geo::CameraModel{}, {0, 0, 0}, 100.0).valid());
  EXPECT_FALSE(GroundProjector(cam, {std::nan(""), 0, 0}, 100.0).valid());
}

// Relief displacement, hand-computed: a level camera 300 m above its nadir sees a point 100 m east
// that stands on a ridge 100 m high (200 m below the camera). The flat-ground projection puts that
// pixel where its ray meets the nadir's plane, 100 x 300 / 200 = 150 m east; the terrain projection
// puts it back at 100 m, and both directions agree on the slope.
TEST(GroundProjector, PlacesPixelsOnTheGivenTerrain) {
  const auto cam = vtest::test_camera();
  const geo::EulerRad level{0, 0, 0};
  // Heights below the camera: a plane rising 1 m per metre east from 300 m below at the nadir.
  const HeightBelow slope = [](const Eigen::Vector2d& en) { return 300.0 - en.x(); };
  const GroundProjector flat(cam, level, 300.0), terrain(cam, level, 300.0, slope);
  ASSERT_TRUE(terrain.valid() && terrain.has_terrain() && !flat.has_terrain());
  const auto px = terrain.ground_en_to_pixel({100.0, 0.0});
  ASSERT_TRUE(px);
  const auto on_plane = flat.pixel_to_ground_en_m(*px);
  const auto on_terrain = terrain.pixel_to_ground_en_m(*px);
  ASSERT_TRUE(on_plane && on_terrain);
  EXPECT_NEAR(on_plane->x(), 150.0, 1e-6);
  EXPECT_NEAR(on_terrain->x(), 100.0, 0.05);
  EXPECT_NEAR(on_terrain->y(), 0.0, 1e-6);
  // Round trip over the frame on rolling terrain (a ridge and a slope), tilted and distorted.
  const HeightBelow rolling = [](const Eigen::Vector2d& en) {
    return 400.0 - 120.0 * std::exp(-std::pow(en.x() - 80.0, 2) / (2 * 90.0 * 90.0)) - 0.2 * en.y();
  };
  const GroundProjector tilted(vo_camera(), {geo::deg2rad(8.0), geo::deg2rad(-4.0), geo::deg2rad(70.0)}, 400.0, rolling);
  int hits = 0;
  for (double u : {10.0, 300.0, 640.0, 1200.0})
    for (double v : {5.0, 360.0, 700.0}) {
      const auto g = tilted.pixel_to_ground_en_m({u, v});
      if (!g) continue;
      ++hits;
      const auto back = tilted.ground_en_to_pixel(*g);
      ASSERT_TRUE(back);
      EXPECT_NEAR(back->x, u, 0.05);
      EXPECT_NEAR(back->y, v, 0.05);
    }
  EXPECT_EQ(hits, 12);
  // Terrain at or above the camera, or too steep for the ray to meet, is a miss, not a wild point.
  const HeightBelow wall = [](const Eigen::Vector2d& en) { return 300.0 - 20.0 * en.x(); };
  const GroundProjector steep(cam, level, 300.0, wall);
  EXPECT_FALSE(steep.pixel_to_ground_en_m({900.0, 359.5}));
  // Unknown heights (NaN: off the DEM) fall back to the nadir's plane.
  const GroundProjector unknown(cam, level, 300.0, [](const Eigen::Vector2d&) { return std::nan(""); });
  const auto g = unknown.pixel_to_ground_en_m(*px);
  ASSERT_TRUE(g);
  EXPECT_NEAR(g->x(), 150.0, 1e-6);
}

// Relief inside the frame: flying north 300 m above the valley floor past a 150 m ridge to the
// east, the flat-ground VO scales the points on the ridge by up to 2x; given the terrain it measures
// the motion as over flat ground.
TEST(VisualOdometry, MeasuresMotionOverReliefWithTheTerrain) {
  const auto cam = vo_camera();
  const double v_mps = 25.0, h_m = 300.0;
  const geo::EulerRad att{0.0, geo::deg2rad(2.0), 0.0};
  const geo::LatLon p0 = geo::destination(ftan().bounds().center(), 225.0, 300.0);
  // Terrain in metres above the valley floor at (east, north) of the first nadir.
  auto ground_m = [](double e, double n) { return 150.0 * std::exp(-std::pow(e - 140.0, 2) / (2 * 100.0 * 100.0)) + 0.1 * n; };
  auto below_at = [&](double north_m) {
    return HeightBelow([=](const Eigen::Vector2d& en) { return h_m + 0.1 * north_m - ground_m(en.x(), north_m + en.y()); });
  };
  const double dt = 1.0 / 3.0;
  double err_flat = 0, err_terrain = 0, dist = 0;
  for (const bool use_terrain : {false, true}) {
    VisualOdometry vo(cam);
    double sum_err = 0;
    int valid = 0;
    for (int i = 0; i < 8; ++i) {
      const double north = v_mps * dt * i;
      // The aircraft holds its height above the floor, which rises 0.1 m per metre north.
      const double below = below_at(north)(Eigen::Vector2d::Zero());
      const ViewPose pose{geo::destination(p0, 0.0, north), att, below, below_at(north)};
      const cv::Mat img = render_view(ftan(), cam, pose);
      ASSERT_FALSE(img.empty());
      VoFrame f{i * dt, img, att, below};
      if (use_terrain) f.height_below = below_at(north);
      const VoResult r = vo.process(f);
      if (i == 0) continue;
      ASSERT_TRUE(r.valid) << r.reason;
      ++valid;
      sum_err += (r.displacement_ne_m - Eigen::Vector2d(v_mps * dt, 0.0)).norm();
      if (use_terrain) dist += v_mps * dt;
    }
    (use_terrain ? err_terrain : err_flat) = sum_err;
    EXPECT_EQ(valid, 7);
  }
  std::printf("[vision] VO past a 150 m ridge 300 m below: error %.2f %% of the distance flat, %.2f %% with the terrain\n",
              100 * err_flat / dist, 100 * err_terrain / dist);
  EXPECT_LT(err_terrain, 0.02 * dist);
  EXPECT_GT(err_flat, 3.0 * err_terrain);
}

// One test for all flights: ctest runs every TEST in its own process, and each would reload the map.
TEST(VisualOdometry, SyntheticFlightsAgainstTruth) {
  {
    SCOPED_TRACE("300 m, 25 m/s, 12 deg/s banked turn");
    const FlightStats s = fly(300.0, 25.0, 12.0, 24, 1);
    EXPECT_EQ(s.valid, s.pairs);
    EXPECT_EQ(s.lost, 0);
    EXPECT_LT(s.rms_m, 1.5);  // attitude noise 0.1 deg x 300 m dominates
    EXPECT_LT(s.max_m, 3.0);
    EXPECT_LT(s.drift_m, 0.02 * s.distance_m);
    EXPECT_GE(s.within_3sigma, 0.9 * s.valid);
  }
  {
    SCOPED_TRACE("800 m, 35 m/s, 20 deg/s turn (~7 deg heading change per frame, 35 deg bank)");
    const FlightStats s = fly(800.0, 35.0, 20.0, 18, 2);
    EXPECT_GE(s.valid, s.pairs - 1);
    EXPECT_LT(s.rms_m, 4.5);  // 0.1 deg attitude noise x 800 m = 1.4 m per axis per frame
    EXPECT_LT(s.drift_m, 0.03 * s.distance_m);
    EXPECT_GE(s.within_3sigma, 0.85 * s.valid);
  }
  {
    // Frames 8-13 over "water": a flat colour with sensor noise. Never a wild displacement: either a
    // valid one close to the truth or a flagged loss; tracking resumes after.
    SCOPED_TRACE("low texture");
    std::mt19937 noise_rng(4);
    const FlightStats s = fly(300.0, 25.0, 0.0, 20, 3, [&](int i, cv::Mat& img) {
      if (i < 8 || i > 13) return;
      img = cv::Mat(img.size(), img.type(), cv::Scalar(70, 80, 60));
      cv::Mat n(img.size(), img.type());
      cv::randn(n, cv::Scalar::all(0), cv::Scalar::all(2));
      img += n;
    });
    EXPECT_GE(s.lost, 6);
    EXPECT_LE(s.lost, 8);
    EXPECT_LT(s.max_m, 3.0);  // the valid ones stay accurate
    EXPECT_GE(s.valid, s.pairs - 8);
  }
  {
    // A cloud covering 60 % of every fourth frame: fewer corners, still accurate or flagged.
    SCOPED_TRACE("partly clouded");
    const FlightStats s = fly(400.0, 25.0, 0.0, 16, 5, [](int i, cv::Mat& img) {
      if (i % 4 == 2) img(cv::Rect(0, 0, img.cols * 6 / 10, img.rows)).setTo(cv::Scalar(230, 230, 230));
    });
    EXPECT_LT(s.max_m, 4.5);
    EXPECT_GE(s.valid, s.pairs - 4);
  }
}

TEST(VisualOdometry, BadInputAndOrthorectification) {
  {
    // Rendering a tilted, rotated, distorted view and orthorectifying it must give back the map.
    const auto cam = vo_camera();
    const geo::LatLon c = ftan().bounds().center();
    const geo::EulerRad att{geo::deg2rad(8.0), geo::deg2rad(-4.0), geo::deg2rad(63.0)};
    const GroundProjector p(cam, att, 350.0);
    const cv::Mat frame = render_view(ftan(), cam, {c, att, 350.0});
    const OrthoImage o = orthorectify(frame, p, 1.0, 1024);
    ASSERT_FALSE(o.empty());
    const int w = o.image.cols, h = o.image.rows;
    // The map window centred on the nadir point at 1 m, same pixel grid.
    const Eigen::Vector2d centre_en = o.pixel_to_en_m((w - 1) / 2.0, (h - 1) / 2.0);
    const geo::LatLon wc = geo::destination(geo::destination(c, 90.0, centre_en.x()), 0.0, centre_en.y());
    const maps::MapWindow mw = ftan().window({wc, 1.0, 0.0, w, h});
    cv::Mat a, b, diff;
    cv::cvtColor(mw.image, a, cv::COLOR_BGR2GRAY);
    o.image.copyTo(b);
    cv::Mat valid;
    cv::erode(o.valid, valid, cv::Mat(), cv::Point(-1, -1), 4);
    cv::absdiff(a, b, diff);
    EXPECT_LT(cv::mean(diff, valid)[0], 6.0);
    EXPECT_GT(cv::countNonZero(valid), w * h / 4);
  }

  const auto cam = vo_camera();
  VisualOdometry vo(cam);
  const geo::EulerRad att{0, 0, 0.3};
  const cv::Mat img = render_view(ftan(), cam, {ftan().bounds().center(), att, 300.0});
  VoResult r = vo.process({0.0, img, att, 300.0});
  EXPECT_FALSE(r.valid);
  EXPECT_FALSE(r.tracking_lost);
  EXPECT_EQ(r.reason, "first frame");
  EXPECT_EQ(r.loss, VoLoss::kFirstFrame);
  EXPECT_GT(r.corners, 100);
  EXPECT_GT(r.cell_coverage, 0.3);
  r = vo.process({0.0, img, att, 300.0});  // time did not advance
  EXPECT_FALSE(r.valid);
  EXPECT_TRUE(r.tracking_lost);
  r = vo.process({1.0, cv::Mat(), att, 300.0});
  EXPECT_TRUE(r.tracking_lost);
  EXPECT_FALSE(r.reason.empty());
  EXPECT_EQ(r.loss, VoLoss::kBadInput);
  EXPECT_STREQ(to_string(r.loss), "bad_input");
  r = vo.process({2.0, img, att, std::nan("")});
  EXPECT_TRUE(r.tracking_lost);
  r = vo.process({3.0, img, att, 300.0});  // re-initialises
  EXPECT_FALSE(r.valid);
  r = vo.process({3.3, img, att, 300.0});  // hovering over the same ground: zero motion
  ASSERT_TRUE(r.valid) << r.reason;
  EXPECT_EQ(r.loss, VoLoss::kNone);
  EXPECT_FALSE(r.reacquired);
  EXPECT_LT(r.displacement_ne_m.norm(), 0.2);
  // A resized frame keeps working (intrinsics follow the image).
  cv::Mat half;
  cv::resize(img, half, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
  VisualOdometry vo2(cam);
  vo2.process({0.0, half, att, 300.0});
  r = vo2.process({0.33, half, att, 300.0});
  EXPECT_TRUE(r.valid) << r.reason;
  r = vo2.process({0.66, cv::Mat(100, 700, CV_8UC3), att, 300.0});
  EXPECT_TRUE(r.tracking_lost);
}

// After frames are lost (a 6 s gap at 25 m/s) LK starts from the last motion (at most 3x it) and
// misses by ~125 m; ORB feature matching re-acquires the pair with no prior, through the same fit
// and gates. Without re-acquisition the same pair is lost.
TEST(VisualOdometry, ReacquiresMotionBeyondLkWithFeatures) {
  const auto cam = vo_camera();
  const double h_m = 400.0, v_mps = 25.0, heading_deg = 40.0;
  const geo::EulerRad att{0.0, geo::deg2rad(2.0), geo::deg2rad(heading_deg)};
  const geo::LatLon p0 = geo::destination(ftan().bounds().center(), 225.0, 300.0);
  auto at = [&](double t_s) { return geo::destination(p0, heading_deg, v_mps * t_s); };
  auto frame = [&](double t_s) { return VoFrame{t_s, render_view(ftan(), cam, {at(t_s), att, h_m}), att, h_m}; };
  const std::vector<double> times{0.0, 1.0 / 3, 2.0 / 3, 1.0, 7.0};
  std::vector<VoFrame> frames;
  for (double t : times) frames.push_back(frame(t));
  const geo::LocalFrame lf({at(1.0).lat_deg, at(1.0).lon_deg, 0.0});
  const Eigen::Vector3d ned = lf.to_ned({at(7.0).lat_deg, at(7.0).lon_deg, 0.0});
  const Eigen::Vector2d truth(ned.x(), ned.y());

  for (const bool reacquire : {false, true}) {
    VoOptions o;
    if (!reacquire) o.reacquire_features = 0;
    VisualOdometry vo(cam, o);
    VoResult r;
    for (size_t i = 0; i + 1 < frames.size(); ++i) {
      r = vo.process(frames[i]);
      if (i > 0) {
        EXPECT_TRUE(r.valid) << r.reason;
        EXPECT_FALSE(r.reacquired);  // LK follows the steady motion by itself
      }
    }
    r = vo.process(frames.back());
    std::printf("[vision] VO after a 6 s gap, re-acquisition %s: valid %d (%s), %d inliers, error %.2f m\n",
                reacquire ? "on" : "off", int(r.valid), r.reason.c_str(), r.inliers,
                r.valid ? (r.displacement_ne_m - truth).norm() : -1.0);
    if (!reacquire) {
      EXPECT_FALSE(r.valid);
      EXPECT_TRUE(r.tracking_lost);
      EXPECT_NE(r.loss, VoLoss::kNone);
      continue;
    }
    ASSERT_TRUE(r.valid) << r.reason;
    EXPECT_TRUE(r.reacquired);
    EXPECT_EQ(r.loss, VoLoss::kNone);
    const Eigen::Vector2d e = r.displacement_ne_m - truth;
    EXPECT_LT(e.norm(), 3.0);
    EXPECT_LE(double(e.transpose() * r.cov_ne_m2.inverse() * e), 9.0);  // inside 3 sigma
    // The next pair is back on LK, started from the re-acquired motion.
    r = vo.process(frame(7.0 + 1.0 / 3));
    EXPECT_TRUE(r.valid) << r.reason;
    EXPECT_FALSE(r.reacquired);
  }
}

// The texture VO sees (grid cells with a corner above its absolute floor) tells a view into cloud
// from ground: the pipeline's early rejection of hopeless match windows rests on it.
TEST(VisualOdometry, CellCoverageTellsCloudFromGround) {
  const auto cam = vo_camera();
  const sim::SensorModel sensor(sim::SensorParams{}, cv::Size(cam.width_px, cam.height_px), 60.0, 7);
  VisualOdometry vo(cam);
  const geo::EulerRad att{0, 0, 0.3};
  const double h_m = 400.0;
  double ground_min = 1.0, cloud_max = 0.0;
  for (int i = 0; i < 6; ++i) {
    const geo::LatLon p = geo::destination(ftan().bounds().center(), 0.0, 300.0 * i - 800.0);
    cv::Mat radiance;
    render_view(ftan(), cam, {p, att, h_m}).convertTo(radiance, CV_32FC3);
    const cv::Mat ground = sensor.expose(radiance, 1.0 * i, {0.0, 0.0}, i);
    const VoResult after = vo.process({2.0 * i, ground, att, h_m});
    ground_min = std::min(ground_min, after.cell_coverage);
    if (i > 0) {
      EXPECT_EQ(after.loss, VoLoss::kNoTexture);  // the cloud before it had nothing to track
    }
    const cv::Mat cloud = sensor.expose(sensor.cloud_radiance(i), 1.0 * i + 0.5, {0.0, 0.0}, i);
    cloud_max = std::max(cloud_max, vo.process({2.0 * i + 1, cloud, att, h_m}).cell_coverage);
  }
  std::printf("[vision] VO cell coverage: ground min %.2f, cloud max %.2f\n", ground_min, cloud_max);
  EXPECT_GT(ground_min, 0.6);
  EXPECT_LT(cloud_max, 0.1);
}
