// Geo core against known values: WGS84 constants, tangent-plane geometry, web-mercator tiles.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "geo/attitude.hpp"
#include "geo/geo.hpp"
#include "geo/web_mercator.hpp"

using namespace orthonav::geo;

TEST(Geodesic, QuarterMeridianAndEquatorDegree) {
  // WGS84 quarter meridian 10 001 965.729 m; one degree of longitude on the equator = a*pi/180.
  EXPECT_NEAR(distance_m({0, 0}, {90, 0}), 10001965.729, 1e-3);
  EXPECT_NEAR(distance_m({0, 10}, {0, 11}), 6378137.0 * std::numbers::pi / 180.0, 1e-3);
  EXPECT_NEAR(bearing_deg({0, 10}, {0, 11}), 90.0, 1e-9);
  EXPECT_NEAR(bearing_deg({46.8, 10.2}, {46.9, 10.2}), 0.0, 1e-9);
  EXPECT_NEAR(bearing_deg({46.8, 10.2}, {46.7, 10.2}), 180.0, 1e-9);
}

TEST(Geodesic, DestinationInvertsDistanceAndBearing) {
  const LatLon a{46.7951, 10.2454};
  const LatLon b = destination(a, 37.5, 1234.5);
  EXPECT_NEAR(distance_m(a, b), 1234.5, 1e-6);
  EXPECT_NEAR(bearing_deg(a, b), 37.5, 1e-7);
}

TEST(LocalFrame, NorthEastDownOfAKnownOffset) {
  const LocalFrame frame({46.7951, 10.2454, 0.0});
  const LatLon north = destination({46.7951, 10.2454}, 0.0, 1000.0);
  const Eigen::Vector3d ned = frame.to_ned({north.lat_deg, north.lon_deg, 0.0});
  EXPECT_NEAR(ned.x(), 1000.0, 0.01);
  EXPECT_NEAR(ned.y(), 0.0, 1e-6);
  // The ellipsoid falls away below the tangent plane by about d^2 / (2R).
  EXPECT_NEAR(ned.z(), 1000.0 * 1000.0 / (2 * 6378137.0), 0.01);
  // 1650 m up, the same angular offset spans (R + h) / R times more.
  const LocalFrame high({46.7951, 10.2454, 1650.0});
  EXPECT_NEAR(high.to_ned({north.lat_deg, north.lon_deg, 1650.0}).x(), 1000.0 * (1 + 1650.0 / 6367000.0), 0.01);
}

TEST(LocalFrame, RoundTripIsExact) {
  const LocalFrame frame({-33.9, 151.2, 40.0});
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(2500, -3100, -400),
                                  Eigen::Vector3d(-15000, 20000, 10)}) {
    EXPECT_LT((frame.to_ned(frame.from_ned(p)) - p).norm(), 1e-6);
    EXPECT_LT((frame.to_enu(frame.from_enu(p)) - p).norm(), 1e-6);
  }
  const auto enu = frame.to_enu(frame.from_ned({10, 20, 30}));
  EXPECT_NEAR(enu.x(), 20, 1e-6);
  EXPECT_NEAR(enu.y(), 10, 1e-6);
  EXPECT_NEAR(enu.z(), -30, 1e-6);
}

TEST(Validity, RejectsNanAndOutOfRange) {
  EXPECT_TRUE(is_valid(LatLon{46.8, 10.2}));
  EXPECT_FALSE(is_valid(LatLon{91.0, 10.2}));
  EXPECT_FALSE(is_valid(LatLon{46.8, 180.5}));
  EXPECT_FALSE(is_valid(LatLon{std::nan(""), 0}));
  EXPECT_FALSE(is_valid(LatLonAlt{0, 0, INFINITY}));
}

TEST(WebMercator, ResolutionOfZoomLevels) {
  EXPECT_NEAR(mercator_resolution_mpp(0), 156543.03392804097, 1e-6);
  EXPECT_NEAR(mercator_resolution_mpp(19), 0.29858214173896974, 1e-12);
  // The Ftan data: z19 is 0.2044 m on the ground at 46.795 N.
  EXPECT_NEAR(ground_resolution_mpp(46.795, 19), 0.2044, 1e-4);
  // The 0.5 m/px requirement: z18 passes at 46.8 N but not at the equator.
  EXPECT_LT(ground_resolution_mpp(46.8, 18), 0.5);
  EXPECT_GT(ground_resolution_mpp(0.0, 18), 0.5);
}

TEST(WebMercator, TilesAndCorners) {
  EXPECT_EQ(tile_at({0.0, 0.0}, 1), (TileXY{1, 1, 1}));
  EXPECT_EQ(tile_at({85.0, -179.9}, 5), (TileXY{0, 0, 5}));
  const LatLon nw = tile_nw_corner(0, 0, 0);
  EXPECT_NEAR(nw.lat_deg, kWebMercatorMaxLatDeg, 1e-9);
  EXPECT_NEAR(nw.lon_deg, -180.0, 1e-12);
  // The shared Ftan set starts at z19 tile (277030, 184812).
  const LatLon ftan = tile_nw_corner(277030, 184812, 19);
  EXPECT_EQ(tile_at({ftan.lat_deg - 1e-7, ftan.lon_deg + 1e-7}, 19), (TileXY{277030, 184812, 19}));
  EXPECT_NEAR(ftan.lon_deg, 10.22141, 1e-5);
  EXPECT_NEAR(ftan.lat_deg, 46.80946, 1e-5);
  double px, py;
  latlon_to_global_px({46.80946, 10.22141}, 19, px, py);
  const LatLon back = global_px_to_latlon(px, py, 19);
  EXPECT_NEAR(back.lat_deg, 46.80946, 1e-12);
  EXPECT_NEAR(back.lon_deg, 10.22141, 1e-12);
}

TEST(WebMercator, Quadkeys) {
  EXPECT_EQ(quadkey({3, 5, 3}), "213");  // the example in Bing Maps' tile-system documentation
  EXPECT_EQ(quadkey({0, 0, 0}), "");
  const TileXY t{277030, 184812, 19};
  EXPECT_EQ(tile_from_quadkey(quadkey(t)), t);
  EXPECT_FALSE(tile_from_quadkey("0124").has_value());
}

TEST(Attitude, EulerQuaternionRoundTrip) {
  const EulerRad e{deg2rad(20), deg2rad(-8), deg2rad(135)};
  const EulerRad back = euler_from_quat(quat_from_euler(e));
  EXPECT_NEAR(back.roll, e.roll, 1e-12);
  EXPECT_NEAR(back.pitch, e.pitch, 1e-12);
  EXPECT_NEAR(back.yaw, e.yaw, 1e-12);
  // Yaw 90 deg turns the body x axis (nose) to east.
  const Eigen::Vector3d nose = quat_from_euler({0, 0, deg2rad(90)}) * Eigen::Vector3d::UnitX();
  EXPECT_NEAR(nose.y(), 1.0, 1e-12);
}

TEST(Attitude, ExpLogAndWrap) {
  const Eigen::Vector3d r(0.3, -0.2, 1.1);
  EXPECT_LT((quat_log(quat_exp(r)) - r).norm(), 1e-12);
  EXPECT_LT(quat_log(quat_exp(Eigen::Vector3d(1e-14, 0, 0))).norm(), 1e-13);
  EXPECT_NEAR(wrap_pi(3 * std::numbers::pi / 2), -std::numbers::pi / 2, 1e-12);
  EXPECT_NEAR(wrap_pi(-std::numbers::pi), std::numbers::pi, 1e-12);
}
