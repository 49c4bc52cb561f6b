// Geodesy for orthonav: WGS84 positions, a local tangent frame (NED/ENU) anchored at a fix,
// geodesic distance and bearing. Pure maths on top of GeographicLib; no I/O, no clocks.
#pragma once

#include <Eigen/Core>

namespace orthonav::geo {

// A WGS84 position. alt_m is height above the WGS84 ellipsoid unless a caller says otherwise.
struct LatLonAlt {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;
};

struct LatLon {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
};

// True when lat/lon are finite and in range ([-90, 90], [-180, 180]).
bool is_valid(const LatLon& p);
bool is_valid(const LatLonAlt& p);

// Local tangent plane anchored at `origin` (exact ellipsoidal conversion, not a flat-earth
// approximation), so positions far from the origin stay correct to the millimetre.
class LocalFrame {
 public:
  explicit LocalFrame(const LatLonAlt& origin);

  const LatLonAlt& origin() const { return origin_; }

  Eigen::Vector3d to_ned(const LatLonAlt& p) const;
  LatLonAlt from_ned(const Eigen::Vector3d& p_ned_m) const;
  Eigen::Vector3d to_enu(const LatLonAlt& p) const;
  LatLonAlt from_enu(const Eigen::Vector3d& p_enu_m) const;

 private:
  LatLonAlt origin_;
  double x0_, y0_, z0_;      // origin in ECEF, metres
  Eigen::Matrix3d r_enu_to_ecef_;
};

// Geodesic (WGS84 ellipsoid) distance in metres and initial bearing in degrees from north, clockwise.
double distance_m(const LatLon& a, const LatLon& b);
double bearing_deg(const LatLon& a, const LatLon& b);
// Point reached from `a` after `distance_m` along initial bearing `bearing_deg`.
LatLon destination(const LatLon& a, double bearing_deg, double distance_m);

// Horizontal distance between two positions via the local frame at `a` (cheap; for scoring).
double horizontal_error_m(const LatLon& a, const LatLon& b);

}  // namespace orthonav::geo
