// The imagery interface the satellite matcher uses: a georeferenced map that can cut a north-up
// (or rotated) window at a requested ground resolution around a position, and says how accurate it
// is where it states so. The GeoTIFF reader and the tile store implement it.
#pragma once

#include <cstdint>

#include <optional>
#include <stdexcept>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "geo/geo.hpp"

namespace orthonav::maps {

// Raised for imagery that cannot be used; the message names the file and what to fix.
class MapError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct GeoBounds {
  double min_lat_deg = 0, max_lat_deg = 0, min_lon_deg = 0, max_lon_deg = 0;
  bool contains(const geo::LatLon& p) const {
    return p.lat_deg >= min_lat_deg && p.lat_deg <= max_lat_deg && p.lon_deg >= min_lon_deg && p.lon_deg <= max_lon_deg;
  }
  geo::LatLon center() const { return {(min_lat_deg + max_lat_deg) / 2, (min_lon_deg + max_lon_deg) / 2}; }
};

struct WindowRequest {
  geo::LatLon center;
  double gsd_m = 1.0;           // ground metres per output pixel
  double up_bearing_rad = 0.0;  // bearing of the window's "up" direction, clockwise from north (0 = north-up)
  int width_px = 512;
  int height_px = 512;
};

// A cut of the map. Pixel (u, v) uses OpenCV's convention (integer coordinates at pixel centres);
// the request centre sits at ((w-1)/2, (h-1)/2). Ground offsets are east/north metres in the tangent
// plane at the centre.
struct MapWindow {
  cv::Mat image;  // CV_8UC3, BGR
  cv::Mat valid;  // CV_8UC1, 255 where the map has imagery
  WindowRequest request;
  double valid_fraction = 0.0;
  // Pixels of the stored imagery read (and pre-filtered) to cut this window: the work it cost,
  // which grows with the stored resolution, not with the window's.
  std::int64_t source_px_read = 0;

  Eigen::Vector2d pixel_to_en_m(double u, double v) const;
  Eigen::Vector2d en_m_to_pixel(const Eigen::Vector2d& en_m) const;
  geo::LatLon pixel_to_latlon(double u, double v) const;
  Eigen::Vector2d latlon_to_pixel(const geo::LatLon& p) const;
};

class MapSource {
 public:
  virtual ~MapSource() = default;
  virtual std::string description() const = 0;
  virtual GeoBounds bounds() const = 0;
  // Ground metres per pixel of the stored imagery at its centre.
  virtual double native_gsd_m() const = 0;
  virtual bool has_imagery_at(const geo::LatLon& p) const = 0;
  // Never throws for a request outside the map: the window's valid mask is then empty.
  virtual MapWindow window(const WindowRequest& request) const = 0;
  // The imagery's stated horizontal accuracy, CE90 (90 % of points within this many metres of their
  // true place), when the map carries one (kAccuracyMetadataKey / kAccuracyGdalItem). Every satellite
  // fix inherits this georeference error, however many there are.
  virtual std::optional<double> stated_accuracy_ce90_m() const { return std::nullopt; }
};

// Where a map states its accuracy: an MBTiles metadata row, a GDAL metadata item of the raster
// (`gdal_edit.py -mo ORTHONAV_ACCURACY_CE90_M=6 map.tif`). Set by `orthonav maps fetch|import
// --accuracy-ce90-m`; an import copies the raster's.
inline constexpr const char* kAccuracyMetadataKey = "orthonav:accuracy_ce90_m";
inline constexpr const char* kAccuracyGdalItem = "ORTHONAV_ACCURACY_CE90_M";
// The stated value in metres; MapError naming `where` and the fix when it is not a number in (0, 1000).
double parse_accuracy_ce90_m(const std::string& text, const std::string& where);
// CE90 of a circular normal error is 2.146 sigma per axis (sqrt(-2 ln 0.1)).
inline double ce90_to_sigma_per_axis_m(double ce90_m) { return ce90_m / 2.1459660262893472; }

}  // namespace orthonav::maps
