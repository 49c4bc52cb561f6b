// Object localization (S6): ray geometry for the nav camera and a gimballed AI camera, flat ground
// and terrain, the first-order covariance against numerical derivatives, and the calibration of the
// reported accuracy on simulated targets whose truth the localizer never sees.
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "localize/object_localizer.hpp"

using namespace orthonav;
using namespace orthonav::localize;

namespace {

geo::CameraModel camera(double fx = 1000.0) {
  geo::CameraModel c;
  c.width_px = 1280, c.height_px = 720;
  c.fx_px = c.fy_px = fx;
  c.cx_px = 639.5, c.cy_px = 359.5;
  c.distortion = {-0.08, 0.02, 0.0005, -0.0003, 0.0};
  c.q_cam_to_body = geo::CameraModel::nadir_mount();
  return c;
}

AircraftState level_at(double alt_m, double yaw_deg = 0.0) {
  AircraftState a;
  a.position = {46.79, 10.24, alt_m};
  a.attitude = {0.0, 0.0, geo::deg2rad(yaw_deg)};
  a.cov_ned_m2.setZero();
  a.cov_attitude_rad2.setZero();
  return a;
}

// Where a ground point appears in the camera (the inverse of the localizer, written independently).
std::optional<cv::Point2d> project(const geo::CameraModel& c, const AircraftState& a, const geo::LatLonAlt& target) {
  const geo::LocalFrame f(a.position);
  const Eigen::Vector3d p = f.to_ned(target);
  const Eigen::Matrix3d r_cam_to_ned = geo::quat_from_euler(a.attitude).toRotationMatrix() * c.q_cam_to_body.toRotationMatrix();
  const Eigen::Vector3d pc = r_cam_to_ned.transpose() * p;
  if (pc.z() <= 0) return std::nullopt;
  const cv::Mat k = (cv::Mat_<double>(3, 3) << c.fx_px, 0, c.cx_px, 0, c.fy_px, c.cy_px, 0, 0, 1);
  std::vector<cv::Point3d> in{{pc.x(), pc.y(), pc.z()}};
  std::vector<cv::Point2d> out;
  cv::projectPoints(in, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), k, cv::Mat(1, 5, CV_64F, const_cast<double*>(c.distortion.data())), out);
  return out[0];
}

// A ground point near where the optical axis meets flat ground at `ground_alt`, `spread` x the slant
// range off it: mostly inside the image (written without the localizer).
std::optional<geo::LatLonAlt> near_axis(const geo::CameraModel& c, const AircraftState& a, double ground_alt, double spread,
                                        std::mt19937& rng) {
  const Eigen::Vector3d axis = geo::quat_from_euler(a.attitude).toRotationMatrix() * c.q_cam_to_body.toRotationMatrix() *
                               Eigen::Vector3d::UnitZ();
  if (axis.z() < 0.1) return std::nullopt;
  const double t = (a.position.alt_m - ground_alt) / axis.z();
  std::normal_distribution<double> n01(0, 1);
  const Eigen::Vector3d p = t * axis + Eigen::Vector3d(spread * t * n01(rng), spread * t * n01(rng), 0.0);
  return geo::LocalFrame(a.position).from_ned({p.x(), p.y(), a.position.alt_m - ground_alt});
}

Eigen::Vector2d ne_of(const geo::LatLonAlt& origin, const geo::LatLonAlt& p) {
  return geo::LocalFrame(origin).to_ned(p).head<2>();
}

}  // namespace

TEST(Localize, NadirCentreIsStraightBelowAndATiltedGimbalLooksAhead) {
  const AircraftState a = level_at(2000.0);
  LocalizeOptions o;
  auto g = localize_pixel(camera(), {639.5, 359.5}, a, {}, 1650.0, o);
  ASSERT_TRUE(g.ok) << g.why;
  EXPECT_LT(ne_of(a.position, g.position).norm(), 1e-6);
  EXPECT_NEAR(g.slant_range_m, 350.0, 1e-6);
  EXPECT_DOUBLE_EQ(g.position.alt_m, 1650.0);
  // Gimbal tilted 45 deg down, panned to the right wing, heading 90 (east): the point is 350 m south.
  const auto ai = gimballed_camera(camera(), {90.0, 45.0, 1.0});
  g = localize_pixel(ai, {639.5, 359.5}, level_at(2000.0, 90.0), {}, 1650.0, o);
  ASSERT_TRUE(g.ok) << g.why;
  const Eigen::Vector2d ne = ne_of(a.position, g.position);
  EXPECT_NEAR(ne.x(), -350.0, 1e-3);
  EXPECT_NEAR(ne.y(), 0.0, 1e-3);
  EXPECT_NEAR(g.slant_range_m, 350.0 * std::sqrt(2.0), 1e-3);
  // Zoom doubles the focal length: a pixel 100 px right of the centre moves half as far.
  const auto z1 = localize_pixel(camera(), {739.5, 359.5}, a, {}, 1650.0, o);
  const auto z2 = localize_pixel(gimballed_camera(camera(), {0.0, 90.0, 2.0}), {739.5, 359.5}, a, {}, 1650.0, o);
  EXPECT_NEAR(ne_of(a.position, z2.position).norm() / ne_of(a.position, z1.position).norm(), 0.5, 0.01);
}

TEST(Localize, ProjectingAndLocalizingRoundTripsOverRandomPosesAndGimbals) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  int checked = 0;
  for (int i = 0; i < 300; ++i) {
    AircraftState a = level_at(1650.0 + 300 + 200 * (u(rng) + 1));
    a.attitude = {geo::deg2rad(15 * u(rng)), geo::deg2rad(8 * u(rng)), geo::deg2rad(180 * u(rng))};
    const auto cam = gimballed_camera(camera(), {180 * u(rng), 50 + 40 * std::abs(u(rng)), 1 + std::abs(u(rng))});
    const auto target_near = near_axis(cam, a, 1650.0, 0.15, rng);
    if (!target_near) continue;
    const geo::LatLonAlt target = *target_near;
    const auto px = project(cam, a, target);
    if (!px || px->x < 0 || px->y < 0 || px->x > 1279 || px->y > 719) continue;
    const auto g = localize_pixel(cam, *px, a, {}, 1650.0);
    if (!g.ok) continue;  // flatter than the minimum depression
    ++checked;
    EXPECT_LT(ne_of(target, g.position).norm(), 1e-3) << i;
  }
  EXPECT_GT(checked, 150);
}

TEST(Localize, CovarianceIsTheNumericalJacobianOfEveryErrorSource) {
  AircraftState a = level_at(2050.0, 30.0);
  a.attitude.roll = geo::deg2rad(10), a.attitude.pitch = geo::deg2rad(-4);
  const auto cam = gimballed_camera(camera(), {40.0, 60.0, 1.5});
  const cv::Point2d px(900.0, 200.0);
  LocalizeOptions none;
  none.pixel_sigma_px = 0.0, none.ground_sigma_m = 0.0;
  const auto base = localize_pixel(cam, px, a, {}, 1650.0, none);
  ASSERT_TRUE(base.ok) << base.why;
  auto moved = [&](const AircraftState& s, double ground, const cv::Point2d& p) {
    const auto g = localize_pixel(cam, p, s, {}, ground, none);
    EXPECT_TRUE(g.ok);
    return ne_of(base.position, g.position);
  };
  // Numerical derivative of the ground point for each source, against the covariance the localizer
  // reports for that source alone (cov = j j^T).
  auto compare = [&](const Eigen::Vector2d& j_num, const Eigen::Matrix2d& cov, const char* what) {
    const Eigen::Matrix2d expect = j_num * j_num.transpose();
    EXPECT_LT((cov - expect).norm(), 1e-3 * std::max(1.0, expect.norm())) << what << "\nreported\n" << cov << "\nnumeric\n" << expect;
  };
  const double d = 1e-3;
  for (int k = 0; k < 3; ++k) {  // position north, east, down
    AircraftState p = a, m = a;
    Eigen::Vector3d dv = Eigen::Vector3d::Zero();
    dv[k] = d;
    const geo::LocalFrame f(a.position);
    p.position = f.from_ned(dv), m.position = f.from_ned(-dv);
    const Eigen::Vector2d j = (moved(p, 1650.0, px) - moved(m, 1650.0, px)) / (2 * d);
    AircraftState s = a;
    s.cov_ned_m2.setZero();
    s.cov_ned_m2(k, k) = 1.0;
    compare(j, localize_pixel(cam, px, s, {}, 1650.0, none).cov_ne_m2, k == 0 ? "north" : k == 1 ? "east" : "down");
  }
  for (int k = 0; k < 3; ++k) {  // attitude: a small rotation about NED north, east, down
    const double e = 1e-6;
    Eigen::Vector3d w = Eigen::Vector3d::Zero();
    w[k] = e;
    const Eigen::Quaterniond q = geo::quat_from_euler(a.attitude);
    AircraftState p = a, m = a;
    p.attitude = geo::euler_from_quat(Eigen::Quaterniond(Eigen::AngleAxisd(e, w.normalized())) * q);
    m.attitude = geo::euler_from_quat(Eigen::Quaterniond(Eigen::AngleAxisd(-e, w.normalized())) * q);
    const Eigen::Vector2d j = (moved(p, 1650.0, px) - moved(m, 1650.0, px)) / (2 * e);
    AircraftState s = a;
    s.cov_attitude_rad2.setZero();
    s.cov_attitude_rad2(k, k) = 1.0;
    compare(j, localize_pixel(cam, px, s, {}, 1650.0, none).cov_ne_m2, "attitude");
  }
  {  // ground height
    const Eigen::Vector2d j = (moved(a, 1650.0 + d, px) - moved(a, 1650.0 - d, px)) / (2 * d);
    LocalizeOptions g = none;
    g.ground_sigma_m = 1.0;
    compare(j, localize_pixel(cam, px, a, {}, 1650.0, g).cov_ne_m2, "ground");
  }
  {  // pixel: the two axes together
    const Eigen::Vector2d ju = (moved(a, 1650.0, px + cv::Point2d(0.01, 0)) - moved(a, 1650.0, px - cv::Point2d(0.01, 0))) / 0.02;
    const Eigen::Vector2d jv = (moved(a, 1650.0, px + cv::Point2d(0, 0.01)) - moved(a, 1650.0, px - cv::Point2d(0, 0.01))) / 0.02;
    LocalizeOptions g = none;
    g.pixel_sigma_px = 1.0;
    const Eigen::Matrix2d cov = localize_pixel(cam, px, a, {}, 1650.0, g).cov_ne_m2;
    const Eigen::Matrix2d expect = ju * ju.transpose() + jv * jv.transpose();
    EXPECT_LT((cov - expect).norm(), 1e-2 * expect.norm()) << cov << "\n" << expect;
  }
}

TEST(Localize, TerrainIsIntersectedWhereTheRayMeetsIt) {
  // A ridge 150 m high, 200 m east of the aircraft, running north-south: a point on its slope seen
  // from a known pose is displaced toward the aircraft compared with flat ground (relief displacement).
  const AircraftState a = level_at(2050.0);
  const geo::LocalFrame f(a.position);
  auto terrain = [&](const geo::LatLon& p) -> std::optional<double> {
    const double east = f.to_ned({p.lat_deg, p.lon_deg, 0.0}).y();
    return 1650.0 + 150.0 * std::exp(-std::pow((east - 300.0) / 120.0, 2));
  };
  const auto cam = gimballed_camera(camera(), {90.0, 50.0, 1.0});  // looking right (east), 50 deg down
  const auto flat = localize_pixel(cam, {639.5, 359.5}, a, {}, 1650.0);
  const auto dem = localize_pixel(cam, {639.5, 359.5}, a, terrain, 1650.0);
  ASSERT_TRUE(flat.ok && dem.ok) << flat.why << dem.why;
  EXPECT_TRUE(dem.terrain_from_dem);
  // On the terrain and on the ray.
  EXPECT_NEAR(dem.position.alt_m, *terrain({dem.position.lat_deg, dem.position.lon_deg}), 0.05);
  const Eigen::Vector3d p = f.to_ned(dem.position);
  const double expect_east = (2050.0 - dem.position.alt_m) / std::tan(geo::deg2rad(50.0));
  EXPECT_NEAR(p.y(), expect_east, 0.1);
  EXPECT_NEAR(p.x(), 0.0, 0.1);
  EXPECT_LT(p.y(), f.to_ned(flat.position).y() - 50.0) << "the ridge stops the ray short of the flat-ground point";
}

TEST(Localize, ARequestsStampGivesHowLongAgoItsPixelWasSeen) {
  const double now = 1798200000.0;
  // no stamp: now; a stamp 0.4 s back: 0.4 s; a few ms ahead (clock jitter): now
  EXPECT_EQ(request_age(std::nullopt, now, 1.5).age_s, 0.0);
  EXPECT_TRUE(request_age(std::nullopt, now, 1.5).error.empty());
  EXPECT_NEAR(request_age(now - 0.4, now, 1.5).age_s, 0.4, 1e-6);
  const auto jitter = request_age(now + 0.05, now, 1.5);
  EXPECT_TRUE(jitter.error.empty());
  EXPECT_EQ(jitter.age_s, 0.0);
  // older than the kept attitude, or well in the future: refused, and the message says why
  const auto old = request_age(now - 2.0, now, 1.5);
  EXPECT_NE(old.error.find("only the last 1.5 s"), std::string::npos) << old.error;
  const auto ahead = request_age(now + 3.0, now, 1.5);
  EXPECT_NE(ahead.error.find("clock"), std::string::npos) << ahead.error;
  EXPECT_FALSE(request_age(std::numeric_limits<double>::quiet_NaN(), now, 1.5).error.empty());
}

TEST(Localize, RefusesWhatItCannotLocate) {
  const AircraftState a = level_at(2000.0);
  EXPECT_FALSE(localize_pixel(gimballed_camera(camera(), {0.0, 0.0, 1.0}), {639.5, 359.5}, a, {}, 1650.0).ok) << "horizon";
  EXPECT_FALSE(localize_pixel(camera(), {-50.0, 10.0}, a, {}, 1650.0).ok) << "outside the image";
  EXPECT_FALSE(localize_pixel(camera(), {std::nan(""), 10.0}, a, {}, 1650.0).ok);
  EXPECT_FALSE(localize_pixel(camera(), {600.0, 300.0}, a, {}, 2100.0).ok) << "below the ground";
  AircraftState bad = a;
  bad.attitude.yaw = std::nan("");
  EXPECT_FALSE(localize_pixel(camera(), {600.0, 300.0}, bad, {}, 1650.0).ok);
  // 3.5 deg down from 350 m above ground: 5.7 km away, beyond the 5 km limit.
  const auto far = localize_pixel(gimballed_camera(camera(), {0.0, 3.5, 1.0}), {639.5, 359.5}, a, {}, 1650.0);
  EXPECT_FALSE(far.ok);
  EXPECT_FALSE(far.why.empty());
}

// Simulated targets: the truth pose and target; the localizer gets the pose with errors drawn from
// the covariances it is told, a detection with pixel noise and a ground height with its error.
TEST(Localize, ReportedAccuracyIsCalibratedOnSimulatedTargets) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u(-1, 1);
  const double sp = 4.0, satt = geo::deg2rad(0.5), syaw = geo::deg2rad(1.5), spx = 2.0, sground = 5.0;
  int n = 0, within1 = 0, within2 = 0;
  std::vector<std::pair<double, double>> by_range;  // slant range, error
  for (int i = 0; i < 3000 && n < 1500; ++i) {
    AircraftState truth = level_at(1650.0 + 250 + 350 * (u(rng) + 1));
    truth.attitude = {geo::deg2rad(20 * u(rng)), geo::deg2rad(6 * u(rng)), geo::deg2rad(180 * u(rng))};
    const auto cam = gimballed_camera(camera(), {180 * u(rng), 35 + 55 * std::abs(u(rng)), 1 + 2 * std::abs(u(rng))});
    const double ground_true = 1650.0 + sground * n01(rng);
    const auto target_near = near_axis(cam, truth, ground_true, 0.2, rng);
    if (!target_near) continue;
    const geo::LatLonAlt target = *target_near;
    auto px = project(cam, truth, target);
    if (!px) continue;
    px->x += spx * n01(rng), px->y += spx * n01(rng);
    if (px->x < 0 || px->y < 0 || px->x > 1279 || px->y > 719) continue;
    AircraftState est = truth;
    est.position = geo::LocalFrame(truth.position).from_ned({sp * n01(rng), sp * n01(rng), 2.0 * n01(rng)});
    const Eigen::Vector3d w(satt * n01(rng), satt * n01(rng), syaw * n01(rng));
    est.attitude = geo::euler_from_quat(Eigen::Quaterniond(Eigen::AngleAxisd(w.norm(), w.normalized())) *
                                        geo::quat_from_euler(truth.attitude));
    est.cov_ned_m2 = Eigen::Vector3d(sp * sp, sp * sp, 4.0).asDiagonal();
    est.cov_attitude_rad2 = Eigen::Vector3d(satt * satt, satt * satt, syaw * syaw).asDiagonal();
    LocalizeOptions o;
    o.pixel_sigma_px = spx, o.ground_sigma_m = sground;
    const auto g = localize_pixel(cam, *px, est, {}, 1650.0, o);
    if (!g.ok) continue;
    ++n;
    const double err = ne_of(target, g.position).norm();
    within1 += err <= g.sigma_h_m;
    within2 += err <= 2 * g.sigma_h_m;
    by_range.push_back({g.slant_range_m, err});
  }
  ASSERT_GT(n, 800);
  const double c1 = double(within1) / n, c2 = double(within2) / n;
  std::sort(by_range.begin(), by_range.end());
  std::printf("[localize] %d simulated targets: reported accuracy holds %.1f %% (1x), %.1f %% (2x)\n", n, 100 * c1, 100 * c2);
  for (int q = 0; q < 4; ++q) {
    std::vector<double> e;
    const size_t a = by_range.size() * q / 4, b = by_range.size() * (q + 1) / 4;
    for (size_t k = a; k < b; ++k) e.push_back(by_range[k].second);
    std::sort(e.begin(), e.end());
    std::printf("[localize]   slant range %4.0f-%4.0f m: median error %.1f m, p95 %.1f m\n", by_range[a].first,
                by_range[b - 1].first, e[e.size() / 2], e[e.size() * 95 / 100]);
  }
  EXPECT_GE(c1, 0.55);
  EXPECT_LE(c1, 0.75);
  EXPECT_GE(c2, 0.95);
  EXPECT_LE(c2, 0.995);
}
