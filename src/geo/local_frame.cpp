#include "geo/geo.hpp"

#include <GeographicLib/Geocentric.hpp>
#include <GeographicLib/Geodesic.hpp>

#include <cmath>

namespace orthonav::geo {

namespace {
const GeographicLib::Geocentric& earth() { return GeographicLib::Geocentric::WGS84(); }
const GeographicLib::Geodesic& geodesic() { return GeographicLib::Geodesic::WGS84(); }
}  // namespace

bool is_valid(const LatLon& p) {
  return std::isfinite(p.lat_deg) && std::isfinite(p.lon_deg) && std::abs(p.lat_deg) <= 90.0 &&
         std::abs(p.lon_deg) <= 180.0;
}

bool is_valid(const LatLonAlt& p) {
  return is_valid(LatLon{p.lat_deg, p.lon_deg}) && std::isfinite(p.alt_m);
}

LocalFrame::LocalFrame(const LatLonAlt& origin) : origin_(origin) {
  std::vector<double> m(9);
  earth().Forward(origin.lat_deg, origin.lon_deg, origin.alt_m, x0_, y0_, z0_, m);
  // GeographicLib returns the ENU->ECEF rotation in row-major order.
  r_enu_to_ecef_ << m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8];
}

Eigen::Vector3d LocalFrame::to_enu(const LatLonAlt& p) const {
  double x, y, z;
  earth().Forward(p.lat_deg, p.lon_deg, p.alt_m, x, y, z);
  return r_enu_to_ecef_.transpose() * Eigen::Vector3d(x - x0_, y - y0_, z - z0_);
}

LatLonAlt LocalFrame::from_enu(const Eigen::Vector3d& p_enu_m) const {
  const Eigen::Vector3d ecef = r_enu_to_ecef_ * p_enu_m + Eigen::Vector3d(x0_, y0_, z0_);
  LatLonAlt out;
  earth().Reverse(ecef.x(), ecef.y(), ecef.z(), out.lat_deg, out.lon_deg, out.alt_m);
  return out;
}

Eigen::Vector3d LocalFrame::to_ned(const LatLonAlt& p) const {
  const Eigen::Vector3d enu = to_enu(p);
  return {enu.y(), enu.x(), -enu.z()};
}

LatLonAlt LocalFrame::from_ned(const Eigen::Vector3d& p_ned_m) const {
  return from_enu(Eigen::Vector3d(p_ned_m.y(), p_ned_m.x(), -p_ned_m.z()));
}

double distance_m(const LatLon& a, const LatLon& b) {
  double s12;
  geodesic().Inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg, s12);
  return s12;
}

double bearing_deg(const LatLon& a, const LatLon& b) {
  double azi1, azi2;
  geodesic().Inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg, azi1, azi2);
  return azi1 < 0.0 ? azi1 + 360.0 : azi1;
}

LatLon destination(const LatLon& a, double bearing, double dist_m) {
  LatLon out;
  geodesic().Direct(a.lat_deg, a.lon_deg, bearing, dist_m, out.lat_deg, out.lon_deg);
  return out;
}

double horizontal_error_m(const LatLon& a, const LatLon& b) { return distance_m(a, b); }

}  // namespace orthonav::geo
