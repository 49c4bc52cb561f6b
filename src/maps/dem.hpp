// Terrain heights from a DEM raster (any GDAL-readable GeoTIFF/VRT in any CRS, band 1, metres in
// the same vertical reference as the flight's altitudes), held in RAM; bilinear lookups by lat/lon.
// VO and the matcher use it for the height above ground under the aircraft instead of flat terrain.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "geo/geo.hpp"
#include "maps/map_source.hpp"

namespace orthonav::maps {

namespace detail {
struct CrsTransforms;
}

struct DemOpenOptions {
  std::string crs_if_missing;  // as RasterOpenOptions
  double min_valid_m = -500.0, max_valid_m = 9000.0;  // heights outside are treated as nodata
};

class Dem {
 public:
  // Throws MapError with the path and the reason when the file cannot be used.
  static Dem open(const std::string& path, const DemOpenOptions& options = {});

  // Terrain height at p (bilinear over the four surrounding posts); nullopt outside the raster or
  // where any of them is nodata. Thread-safe.
  std::optional<double> elevation_m(const geo::LatLon& p) const;

  GeoBounds bounds() const { return bounds_; }
  double post_spacing_m() const { return spacing_m_; }
  std::string description() const;

 private:
  Dem() = default;
  std::string path_;
  cv::Mat heights_;  // CV_32F
  cv::Mat valid_;    // CV_8U, 255 = a height
  std::array<double, 6> inv_geotransform_{};
  std::shared_ptr<detail::CrsTransforms> transforms_;
  GeoBounds bounds_;
  double spacing_m_ = 0.0;
};

}  // namespace orthonav::maps
