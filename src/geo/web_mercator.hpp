// Web-mercator (EPSG:3857) XYZ tile maths: tile <-> lat/lon, Bing quadkeys, and the ground
// resolution of a zoom level at a latitude. Used by the tile store and for imagery validation.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "geo/geo.hpp"

namespace orthonav::geo {

inline constexpr int kTileSizePx = 256;
inline constexpr double kWebMercatorMaxLatDeg = 85.05112877980659;
inline constexpr double kEarthEquatorialRadiusM = 6378137.0;

struct TileXY {
  int x = 0;
  int y = 0;
  int zoom = 0;
  bool operator==(const TileXY&) const = default;
};

// Tile containing the point (latitude clamped to the web-mercator range).
TileXY tile_at(const LatLon& p, int zoom);
// North-west corner of a tile; (x+1, y+1) gives its south-east corner.
LatLon tile_nw_corner(int x, int y, int zoom);
// Fractional global pixel coordinates at a zoom (256 px tiles) and back.
void latlon_to_global_px(const LatLon& p, int zoom, double& px, double& py);
LatLon global_px_to_latlon(double px, double py, int zoom);

// Bing Maps quadkey: one digit per zoom level.
std::string quadkey(const TileXY& t);
// Inverse of quadkey(); nullopt for a string with a digit other than 0-3 or longer than 30.
std::optional<TileXY> tile_from_quadkey(const std::string& key);

// Ground metres per pixel at `zoom` and latitude: 2*pi*R*cos(lat) / (256 * 2^zoom).
double ground_resolution_mpp(double lat_deg, int zoom);
// Web-mercator metres per pixel (the grid spacing, without the cos(lat) factor).
double mercator_resolution_mpp(int zoom);

}  // namespace orthonav::geo
