// A georeferenced raster held in RAM: any GDAL-readable GeoTIFF/VRT in any projection, or a plain
// image with a world file. Converts between lat/lon and raster pixels exactly (through the raster's
// own CRS), and serves MapSource windows by reprojecting onto a local tangent plane.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <vector>

#include "maps/map_source.hpp"

namespace orthonav::maps {

namespace detail {
struct CrsTransforms;
}

struct RasterOpenOptions {
  // Read at about this ground resolution (area-averaged) instead of the native one; 0 = native.
  double target_gsd_m = 0.0;
  // CRS to assume when the file carries none (a world file without .prj), e.g. "EPSG:2056".
  std::string crs_if_missing;
};

class GeoRaster final : public MapSource {
 public:
  // Throws MapError with the path and the reason when the file cannot be used.
  static GeoRaster open(const std::string& path, const RasterOpenOptions& options = {});

  // The same georeference with other pixels (for example a seasonal variant of the imagery).
  GeoRaster with_image(const cv::Mat& image_bgr) const;

  const cv::Mat& image() const { return image_; }      // CV_8UC3 BGR
  const cv::Mat& valid_mask() const { return valid_; }  // CV_8UC1, 255 = imagery
  const std::string& path() const { return path_; }
  std::string crs_wkt() const;

  // Pixel coordinates in OpenCV convention (pixel centres at integers).
  cv::Point2d pixel_at(const geo::LatLon& p) const;
  geo::LatLon latlon_at(const cv::Point2d& px) const;
  // Batch form; much cheaper per point.
  void pixels_at(const std::vector<geo::LatLon>& points, std::vector<cv::Point2d>& out) const;
  // Valid-imagery test at a pixel (nearest), false outside the raster.
  bool valid_at_pixel(const cv::Point2d& px) const;

  std::string description() const override;
  GeoBounds bounds() const override { return bounds_; }
  double native_gsd_m() const override { return gsd_m_; }
  bool has_imagery_at(const geo::LatLon& p) const override { return valid_at_pixel(pixel_at(p)); }
  MapWindow window(const WindowRequest& request) const override;
  std::optional<double> stated_accuracy_ce90_m() const override { return accuracy_ce90_m_; }

 private:
  GeoRaster() = default;

  std::string path_;
  cv::Mat image_;
  cv::Mat valid_;
  std::array<double, 6> geotransform_{};  // GDAL convention, scaled to the image actually held
  std::array<double, 6> inv_geotransform_{};
  std::shared_ptr<detail::CrsTransforms> transforms_;
  GeoBounds bounds_;
  double gsd_m_ = 0.0;
  std::optional<double> accuracy_ce90_m_;
};

}  // namespace orthonav::maps
