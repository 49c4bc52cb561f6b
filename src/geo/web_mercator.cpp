#include "geo/web_mercator.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace orthonav::geo {

namespace {
constexpr double kPi = std::numbers::pi;
double world_px(int zoom) { return kTileSizePx * std::ldexp(1.0, zoom); }
}  // namespace

void latlon_to_global_px(const LatLon& p, int zoom, double& px, double& py) {
  const double lat = std::clamp(p.lat_deg, -kWebMercatorMaxLatDeg, kWebMercatorMaxLatDeg) * kPi / 180.0;
  const double n = world_px(zoom);
  px = (p.lon_deg + 180.0) / 360.0 * n;
  py = (1.0 - std::log(std::tan(lat) + 1.0 / std::cos(lat)) / kPi) / 2.0 * n;
}

LatLon global_px_to_latlon(double px, double py, int zoom) {
  const double n = world_px(zoom);
  const double lon = px / n * 360.0 - 180.0;
  const double lat = std::atan(std::sinh(kPi * (1.0 - 2.0 * py / n))) * 180.0 / kPi;
  return {lat, lon};
}

TileXY tile_at(const LatLon& p, int zoom) {
  double px, py;
  latlon_to_global_px(p, zoom, px, py);
  const int max_index = (1 << zoom) - 1;
  return {std::clamp(static_cast<int>(std::floor(px / kTileSizePx)), 0, max_index),
          std::clamp(static_cast<int>(std::floor(py / kTileSizePx)), 0, max_index), zoom};
}

LatLon tile_nw_corner(int x, int y, int zoom) {
  return global_px_to_latlon(static_cast<double>(x) * kTileSizePx, static_cast<double>(y) * kTileSizePx, zoom);
}

std::string quadkey(const TileXY& t) {
  std::string key;
  key.reserve(static_cast<size_t>(t.zoom));
  for (int level = t.zoom; level > 0; --level) {
    const int mask = 1 << (level - 1);
    char digit = '0';
    if (t.x & mask) digit += 1;
    if (t.y & mask) digit += 2;
    key.push_back(digit);
  }
  return key;
}

std::optional<TileXY> tile_from_quadkey(const std::string& key) {
  if (key.size() > 30) return std::nullopt;
  TileXY t{0, 0, static_cast<int>(key.size())};
  for (size_t i = 0; i < key.size(); ++i) {
    const int mask = 1 << (t.zoom - 1 - static_cast<int>(i));
    switch (key[i]) {
      case '0': break;
      case '1': t.x |= mask; break;
      case '2': t.y |= mask; break;
      case '3': t.x |= mask; t.y |= mask; break;
      default: return std::nullopt;
    }
  }
  return t;
}

double mercator_resolution_mpp(int zoom) { return 2.0 * kPi * kEarthEquatorialRadiusM / world_px(zoom); }

double ground_resolution_mpp(double lat_deg, int zoom) {
  return mercator_resolution_mpp(zoom) * std::cos(lat_deg * kPi / 180.0);
}

}  // namespace orthonav::geo
