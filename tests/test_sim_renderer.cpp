// Simulator camera and renderer geometry: a bright blob at a known place on a synthetic GeoTIFF is
// rendered where project() says it is (sub-pixel), at several attitudes and altitudes, through
// the distortion, the coarse ray grid and the mip pyramid.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "sim/camera.hpp"
#include "sim/geotiff.hpp"
#include "sim/renderer.hpp"
#include "sim/sensor.hpp"

namespace orthonav::sim {
namespace {

namespace fs = std::filesystem;

constexpr double kMapGsdM = 0.5;
constexpr int kMapPx = 2400;                  // 1.2 km square
constexpr double kBlobSigmaM = 2.5;
const cv::Point2d kBlobPx(1203.3, 1187.6);    // deliberately off the pixel grid
constexpr double kBackground = 30.0, kBlobPeak = 200.0;

class SimRenderer : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("orthonav_test_sim_renderer_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    cv::Mat img(kMapPx, kMapPx, CV_8UC3);
    const double s_px = kBlobSigmaM / kMapGsdM;
    for (int y = 0; y < kMapPx; ++y) {
      for (int x = 0; x < kMapPx; ++x) {
        const double r2 = (x - kBlobPx.x) * (x - kBlobPx.x) + (y - kBlobPx.y) * (y - kBlobPx.y);
        const auto v = cv::saturate_cast<uint8_t>(kBackground + kBlobPeak * std::exp(-0.5 * r2 / (s_px * s_px)));
        img.at<cv::Vec3b>(y, x) = cv::Vec3b(v, v, v);
      }
    }
    // UTM 32N near 46.8 N, 9.8 E.
    write_geotiff(dir_ / "blob.tif", img, {580000.0, kMapGsdM, 0.0, 5184000.0, 0.0, -kMapGsdM}, "EPSG:32632");
    raster_ = new maps::GeoRaster(maps::GeoRaster::open((dir_ / "blob.tif").string()));
  }
  static void TearDownTestSuite() {
    delete raster_;
    fs::remove_all(dir_);
  }

  // Renders the blob from `height_m` with the given attitude, the optical axis meeting the ground
  // near the blob; returns (rendered centroid, projected blob centre).
  static std::pair<Eigen::Vector2d, Eigen::Vector2d> render_blob(double height_m, const geo::EulerRad& att,
                                                                 const Eigen::Vector2d& aim_offset_m) {
    const geo::LatLon blob = raster_->latlon_at(kBlobPx);
    const double ground_alt = 1200.0;
    // Frame origin away from the blob, as in a flight.
    const geo::LocalFrame frame({blob.lat_deg + 0.001, blob.lon_deg - 0.0015, ground_alt});
    const Eigen::Vector3d blob_ned = frame.to_ned({blob.lat_deg, blob.lon_deg, ground_alt});
    const double ground_down = blob_ned.z();
    const geo::CameraModel cam = make_nadir_camera(320, 240, 60.0);
    const Eigen::Quaterniond q = geo::quat_from_euler(att);
    CameraPose pose = camera_pose(cam, Eigen::Vector3d::Zero(), q);
    const Eigen::Vector3d axis = pose.q_cam_to_ned * Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d to_ground = axis * (height_m / axis.z());
    pose.p_ned_m = Eigen::Vector3d(blob_ned.x() + aim_offset_m.x(), blob_ned.y() + aim_offset_m.y(), ground_down - height_m) -
                   Eigen::Vector3d(to_ground.x(), to_ground.y(), 0.0);
    const auto expected = project(cam, pose, blob_ned);
    EXPECT_TRUE(expected.has_value());
    const Renderer renderer(*raster_, frame, cam, ground_down, 16);
    const RenderedView view = renderer.render(pose);
    // Intensity-weighted centroid of (value - background) in a window around the expectation.
    cv::Mat grey;
    cv::extractChannel(view.radiance_bgr, grey, 1);
    const int half = 30;
    double sw = 0.0, sx = 0.0, sy = 0.0;
    for (int v = std::max(0, int(expected->y()) - half); v <= std::min(cam.height_px - 1, int(expected->y()) + half); ++v) {
      for (int u = std::max(0, int(expected->x()) - half); u <= std::min(cam.width_px - 1, int(expected->x()) + half); ++u) {
        const double w = std::max(0.0, grey.at<float>(v, u) - kBackground);
        sw += w;
        sx += w * u;
        sy += w * v;
      }
    }
    EXPECT_GT(sw, 0.0);
    return {Eigen::Vector2d(sx / sw, sy / sw), *expected};
  }

  static fs::path dir_;
  static maps::GeoRaster* raster_;
};
fs::path SimRenderer::dir_;
maps::GeoRaster* SimRenderer::raster_ = nullptr;

struct Case {
  const char* name;
  double height_m;
  geo::EulerRad att;
  Eigen::Vector2d aim_m;
};

TEST_F(SimRenderer, BlobLandsWhereProjectSays) {
  const std::vector<Case> cases{
      {"level 150 m", 150.0, {0.0, 0.0, 0.0}, {3.0, -2.0}},
      {"rolled 20 deg", 150.0, {geo::deg2rad(20.0), 0.0, 0.0}, {-10.0, 14.0}},
      {"pitched 10 deg", 150.0, {0.0, geo::deg2rad(10.0), 0.0}, {12.0, 5.0}},
      {"yawed 37 deg", 150.0, {0.0, 0.0, geo::deg2rad(37.0)}, {-20.0, -25.0}},
      {"combined", 150.0, {geo::deg2rad(-15.0), geo::deg2rad(6.0), geo::deg2rad(123.0)}, {25.0, 10.0}},
      {"low 60 m (upsampled map)", 60.0, {geo::deg2rad(8.0), geo::deg2rad(3.0), geo::deg2rad(-70.0)}, {-6.0, 9.0}},
      {"high 400 m (mip levels)", 400.0, {geo::deg2rad(12.0), geo::deg2rad(-4.0), geo::deg2rad(200.0)}, {40.0, -30.0}},
      {"high 400 m banked 30", 400.0, {geo::deg2rad(30.0), geo::deg2rad(2.0), geo::deg2rad(75.0)}, {-50.0, 60.0}},
  };
  for (const Case& c : cases) {
    const auto [got, expected] = render_blob(c.height_m, c.att, c.aim_m);
    EXPECT_LT((got - expected).norm(), 0.5) << c.name << ": rendered " << got.transpose() << " projected "
                                            << expected.transpose();
  }
}

TEST(SimCamera, ProjectMatchesOpenCv) {
  const geo::CameraModel cam = make_nadir_camera(960, 720, 60.0);
  const CameraPose pose = camera_pose(cam, Eigen::Vector3d(10, -20, -400),
                                      geo::quat_from_euler({geo::deg2rad(12), geo::deg2rad(-5), geo::deg2rad(140)}));
  std::vector<cv::Point3d> obj;
  std::vector<Eigen::Vector2d> ours;
  for (int i = -3; i <= 3; ++i) {
    for (int j = -3; j <= 3; ++j) {
      const Eigen::Vector3d g = pose.p_ned_m + pose.q_cam_to_ned * Eigen::Vector3d(0.09 * i, 0.07 * j, 1.0) * 400.0;
      const Eigen::Vector3d c = pose.q_cam_to_ned.conjugate() * (g - pose.p_ned_m);
      obj.emplace_back(c.x(), c.y(), c.z());
      ours.push_back(*project(cam, pose, g));
    }
  }
  const cv::Matx33d k(cam.fx_px, 0, cam.cx_px, 0, cam.fy_px, cam.cy_px, 0, 0, 1);
  std::vector<cv::Point2d> cvpx;
  cv::projectPoints(obj, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), k,
                    std::vector<double>(cam.distortion.begin(), cam.distortion.end()), cvpx);
  for (size_t i = 0; i < obj.size(); ++i) {
    EXPECT_NEAR(ours[i].x(), cvpx[i].x, 1e-9);
    EXPECT_NEAR(ours[i].y(), cvpx[i].y, 1e-9);
  }
  // ground_point inverts project.
  for (const Eigen::Vector2d& px : {Eigen::Vector2d(0, 0), Eigen::Vector2d(959, 719), Eigen::Vector2d(123.4, 567.8)}) {
    const auto g = ground_point(cam, pose, px, 0.0);
    ASSERT_TRUE(g.has_value());
    EXPECT_NEAR(g->z(), 0.0, 1e-9);
    EXPECT_LT((*project(cam, pose, *g) - px).norm(), 1e-7);
  }
}

TEST(SimCamera, NadirCameraLooksDownWithNoseUp) {
  const geo::CameraModel cam = make_nadir_camera(640, 480, 60.0);
  const CameraPose pose = camera_pose(cam, Eigen::Vector3d(0, 0, -100), Eigen::Quaterniond::Identity());
  const Eigen::Vector2d centre = *project(cam, pose, Eigen::Vector3d(0, 0, 0));
  EXPECT_NEAR(centre.x(), cam.cx_px, 1e-9);
  EXPECT_NEAR(centre.y(), cam.cy_px, 1e-9);
  EXPECT_LT(project(cam, pose, Eigen::Vector3d(10, 0, 0))->y(), cam.cy_px);  // ahead (north) = image up
  EXPECT_GT(project(cam, pose, Eigen::Vector3d(0, 10, 0))->x(), cam.cx_px);  // right wing (east) = image right
}

TEST(SimSensor, MotionBlurKernelIsCentredAndNormalised) {
  for (const Eigen::Vector2d& b : {Eigen::Vector2d(0.1, 0.0), Eigen::Vector2d(0.7, 0.3), Eigen::Vector2d(3.3, -1.2)}) {
    const cv::Mat k = motion_blur_kernel(b);
    double s = 0, sx = 0, sy = 0, sxx = 0;
    for (int y = 0; y < k.rows; ++y)
      for (int x = 0; x < k.cols; ++x) {
        const double w = k.at<float>(y, x);
        s += w;
        sx += w * (x - k.cols / 2);
        sy += w * (y - k.rows / 2);
        sxx += w * (x - k.cols / 2) * (x - k.cols / 2);
      }
    EXPECT_NEAR(s, 1.0, 1e-5);
    EXPECT_NEAR(sx, 0.0, 1e-5);
    EXPECT_NEAR(sy, 0.0, 1e-5);
    if (b.norm() > 1.0) {
      EXPECT_GT(sxx, 0.5);  // actually spread along x
    }
  }
}

TEST_F(SimRenderer, ViewOffTheMapReportsMissingImagery) {
  const geo::LatLon corner = raster_->latlon_at({0.0, 0.0});
  const geo::LocalFrame frame({corner.lat_deg, corner.lon_deg, 0.0});
  const geo::CameraModel cam = make_nadir_camera(160, 120, 60.0);
  const Renderer renderer(*raster_, frame, cam, 0.0, 16);
  const RenderedView view = renderer.render(camera_pose(cam, Eigen::Vector3d(0, 0, -100), Eigen::Quaterniond::Identity()));
  EXPECT_GT(view.missing_fraction, 0.6);
  EXPECT_LT(view.missing_fraction, 0.9);
  EXPECT_EQ(view.valid.at<uint8_t>(0, 0), 0);
  EXPECT_EQ(view.valid.at<uint8_t>(119, 159), 255);
}

}  // namespace
}  // namespace orthonav::sim

namespace orthonav::sim {
namespace {

// Renders the blob from a level nadir camera `height_m` above the base ground, the blob `offset_ne_m`
// from the nadir point and on ground raised by `raise_m` (a mesa flat around the blob); returns the
// blob's centroid in the image.
Eigen::Vector2d render_on_relief(const maps::GeoRaster& raster, double height_m, double raise_m,
                                 const Eigen::Vector2d& offset_ne_m, const geo::CameraModel& cam) {
  const geo::LatLon blob = raster.latlon_at(kBlobPx);
  const double ground_alt = 1200.0;
  const geo::LocalFrame frame({blob.lat_deg, blob.lon_deg, ground_alt});  // the blob at the origin
  const Terrain mesa = Terrain::sampled(-600.0, -600.0, 1200.0, 1200.0, 5.0, [raise_m](double n, double e) {
    const double r = std::hypot(n, e);
    const double up = r < 150.0 ? raise_m : r > 250.0 ? 0.0 : raise_m * (250.0 - r) / 100.0;
    return -up;
  });
  CameraPose pose = camera_pose(cam, Eigen::Vector3d(-offset_ne_m.x(), -offset_ne_m.y(), -height_m),
                                geo::quat_from_euler({0.0, 0.0, 0.0}));
  const Renderer renderer(raster, frame, cam, mesa, Misregistration{}, 4);
  const RenderedView view = renderer.render(pose);
  cv::Mat grey;
  cv::extractChannel(view.radiance_bgr, grey, 1);
  double sw = 0.0, sx = 0.0, sy = 0.0;
  for (int v = 0; v < cam.height_px; ++v)
    for (int u = 0; u < cam.width_px; ++u) {
      const double w = std::max(0.0, grey.at<float>(v, u) - kBackground - 5.0);
      sw += w, sx += w * u, sy += w * v;
    }
  EXPECT_GT(sw, 0.0);
  return {sx / sw, sy / sw};
}

}  // namespace

TEST_F(SimRenderer, ReliefDisplacesAPointAsAHandComputedPinholeSays) {
  // GIVEN a distortion-free 320x240 camera, level, nose north, 400 m above the base ground; the blob
  // 60 m north and 40 m east of the nadir point. Camera axes (nadir mount): x = east, y = south.
  const geo::CameraModel cam = make_nadir_camera(320, 240, 60.0, {0.0, 0.0, 0.0, 0.0, 0.0});
  const double f = cam.fx_px, cx = cam.cx_px, cy = cam.cy_px;
  const Eigen::Vector2d offset(60.0, 40.0);
  for (const double raise : {0.0, 100.0, 250.0}) {
    // WHEN the blob's ground is raised by `raise` (the depth to it is 400 - raise)
    const Eigen::Vector2d got = render_on_relief(*raster_, 400.0, raise, offset, cam);
    // THEN it appears at u = cx + f * east / depth, v = cy - f * north / depth
    const double depth = 400.0 - raise;
    const Eigen::Vector2d expected(cx + f * offset.y() / depth, cy - f * offset.x() / depth);
    std::printf("[relief] ground raised %.0f m: blob at (%.2f, %.2f) px, hand-computed (%.2f, %.2f) px\n", raise,
                got.x(), got.y(), expected.x(), expected.y());
    EXPECT_LT((got - expected).norm(), 0.3) << "raised " << raise << " m";
  }
  // (250 m of relief moves this point f * 72 m * (1/150 - 1/400) = 83 px: the displacement a flat world hid.)
}

TEST(SimTerrain, RaysMeetTheFirstSurfaceAndTheFieldsAreSmooth) {
  // A 100 m step 50 m north of the origin: a ray from 50 m up, slanting gently north, meets its wall
  // (bilinear over the 1 m cell: down = -40 at n = 50.4), not the plateau behind it...
  const Terrain step = Terrain::sampled(-500.0, -500.0, 1000.0, 1000.0, 1.0,
                                        [](double n, double) { return n > 50.0 ? -100.0 : 0.0; });
  const auto hit = step.intersect({0.0, 0.0, -50.0}, Eigen::Vector3d(1.0, 0.0, 0.2).normalized());
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->x(), 50.4, 0.05);
  EXPECT_NEAR(hit->z(), -39.9, 0.05);
  // ...and one from 300 m up passes over the wall and lands on the plateau.
  const auto over = step.intersect({0.0, 0.0, -300.0}, Eigen::Vector3d(0.5, 0.0, 1.0).normalized());
  ASSERT_TRUE(over.has_value());
  EXPECT_NEAR(over->x(), 100.0, 0.05);
  EXPECT_NEAR(over->z(), -100.0, 0.05);
  // Looking up, or starting under the ground: no hit.
  EXPECT_FALSE(step.intersect({0.0, 0.0, -300.0}, Eigen::Vector3d(0.0, 0.0, -1.0)).has_value());
  EXPECT_FALSE(step.intersect({100.0, 0.0, -50.0}, Eigen::Vector3d(0.0, 0.0, 1.0)).has_value());
  // Flat terrain is the old plane exactly.
  const auto flat = Terrain::flat(10.0).intersect({1.0, 2.0, -90.0}, Eigen::Vector3d(0.1, -0.2, 1.0));
  ASSERT_TRUE(flat.has_value());
  EXPECT_DOUBLE_EQ(flat->z(), 10.0);
  // The smooth field has the RMS asked for (over a large area) and no jumps.
  const SmoothField field(8.0, 300.0, 42);
  double s2 = 0.0, max_jump = 0.0;
  int n = 0;
  for (double north = -3000.0; north <= 3000.0; north += 25.0)
    for (double east = -3000.0; east <= 3000.0; east += 25.0, ++n) {
      const double v = field.at(north, east);
      s2 += v * v;
      max_jump = std::max(max_jump, std::abs(field.at(north, east + 1.0) - v));
    }
  EXPECT_NEAR(std::sqrt(s2 / n), 8.0, 1.5);
  EXPECT_LT(max_jump, 1.0);  // per metre: slopes, not steps
  EXPECT_EQ(SmoothField().at(1.0, 2.0), 0.0);
}

}  // namespace orthonav::sim
