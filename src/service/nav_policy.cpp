#include "service/nav_policy.hpp"

#include <algorithm>
#include <cmath>

namespace orthonav::service {

const char* to_string(Confidence c) {
  switch (c) {
    case Confidence::kNone: return "none";
    case Confidence::kHigh: return "high";
    case Confidence::kMedium: return "medium";
    case Confidence::kLow: return "low";
    case Confidence::kVeryLow: return "very_low";
    case Confidence::kManual: return "manual";
  }
  return "?";
}

Source parse_source(std::string_view s) {
  if (s == "init") return Source::kInit;
  if (s == "dr") return Source::kDeadReckoning;
  if (s == "vo") return Source::kVisualOdometry;
  if (s == "sat") return Source::kSatellite;
  if (s == "hint") return Source::kHint;
  return Source::kUnknown;
}

Level level_for(Source source, double sigma) {
  if (source == Source::kHint) return {Confidence::kManual, 3, 6};
  Level l;
  if (sigma <= 20.0) l = {Confidence::kHigh, 3, 12};
  else if (sigma <= 50.0) l = {Confidence::kMedium, 3, 8};
  else if (sigma <= 100.0) l = {Confidence::kLow, 2, 4};
  else l = {Confidence::kVeryLow, 1, 1};
  if (l.confidence == Confidence::kHigh && source != Source::kSatellite) l = {Confidence::kMedium, 3, 8};
  return l;
}

std::optional<fc::GpsOutput> gps_output_at(const NavSnapshot& s, double now_t_s, const NavPolicyConfig& cfg) {
  if (!s.valid) return std::nullopt;
  const double age = std::max(0.0, now_t_s - s.t_s);
  if (!(age <= cfg.invalid_after_s)) return std::nullopt;  // also catches NaN
  // Constant-velocity extrapolation over at most a few seconds: WGS84 radii of curvature are exact
  // enough (sub-centimetre over 100 m).
  constexpr double a = 6378137.0, e2 = 6.69437999014e-3, kDeg = 3.141592653589793 / 180.0;
  const double sl = std::sin(s.lat_deg * kDeg);
  const double w = std::sqrt(1.0 - e2 * sl * sl);
  const double m_radius = a * (1.0 - e2) / (w * w * w);
  const double n_radius = a / w;
  const double cl = std::max(1e-6, std::cos(s.lat_deg * kDeg));

  fc::GpsOutput o;
  o.lat_deg = s.lat_deg + s.vn_mps * age / m_radius / kDeg;
  o.lon_deg = s.lon_deg + s.ve_mps * age / (n_radius * cl) / kDeg;
  if (o.lon_deg > 180.0) o.lon_deg -= 360.0;
  if (o.lon_deg < -180.0) o.lon_deg += 360.0;
  o.alt_msl_m = s.alt_msl_m - (cfg.send_vertical_velocity ? s.vd_mps * age : 0.0);
  const double speed_sigma = std::max(cfg.min_speed_accuracy_mps, s.speed_sigma_mps);
  const double sigma = s.horiz_sigma_m + speed_sigma * age;
  const Level l = level_for(s.source, sigma);
  o.horiz_accuracy_m = sigma;
  o.hdop = std::clamp(sigma * cfg.hdop_per_m, 0.5, 99.0);
  o.fix_type = l.fix_type;
  o.satellites_visible = l.satellites;
  o.vn_mps = s.vn_mps;
  o.ve_mps = s.ve_mps;
  if (cfg.send_vertical_velocity) o.vd_mps = s.vd_mps;
  o.speed_accuracy_mps = speed_sigma;
  return o;
}

}  // namespace orthonav::service
