#include "maps/dem.hpp"

#include <algorithm>
#include <cmath>

#include "maps/gdal_support.hpp"

namespace orthonav::maps {

Dem Dem::open(const std::string& path, const DemOpenOptions& options) {
  const detail::DatasetPtr ds = detail::open_dataset(path, "DEM");
  const int width = ds->GetRasterXSize(), height = ds->GetRasterYSize();
  if (width < 2 || height < 2) throw MapError("DEM '" + path + "': needs at least 2x2 posts");
  const std::array<double, 6> gt = detail::geotransform_of(*ds, path, "DEM");
  Dem d;
  d.path_ = path;
  d.transforms_ = detail::transforms_of(*ds, path, "DEM", options.crs_if_missing);
  std::array<double, 6> inv{};
  if (!GDALInvGeoTransform(const_cast<double*>(gt.data()), inv.data()))
    throw MapError("DEM '" + path + "': geotransform is not invertible");
  d.inv_geotransform_ = inv;

  GDALRasterBand* band = ds->GetRasterBand(1);
  d.heights_.create(height, width, CV_32F);
  if (band->RasterIO(GF_Read, 0, 0, width, height, d.heights_.data, width, height, GDT_Float32, 0, 0) != CE_None)
    throw MapError("DEM '" + path + "': read failed (" + std::string(CPLGetLastErrorMsg()) + "); the file may be truncated or corrupt");
  cv::Mat mask(height, width, CV_8U);
  if (band->GetMaskBand()->RasterIO(GF_Read, 0, 0, width, height, mask.data, width, height, GDT_Byte, 0, 0) != CE_None)
    throw MapError("DEM '" + path + "': cannot read its nodata mask");
  d.valid_ = cv::Mat::zeros(height, width, CV_8U);
  int n_valid = 0;
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c) {
      const float h = d.heights_.at<float>(r, c);
      if (mask.at<uint8_t>(r, c) && std::isfinite(h) && h >= options.min_valid_m && h <= options.max_valid_m) {
        d.valid_.at<uint8_t>(r, c) = 255;
        ++n_valid;
      }
    }
  if (n_valid == 0) throw MapError("DEM '" + path + "': no valid heights (all nodata or outside " +
                                   std::to_string(int(options.min_valid_m)) + ".." + std::to_string(int(options.max_valid_m)) + " m)");

  d.bounds_ = detail::raster_bounds(gt, *d.transforms_, width, height);
  auto corner = [&](double col, double row) { return detail::pixel_to_latlon(gt, *d.transforms_, col, row); };
  const geo::LatLon c0 = corner(width / 2.0, height / 2.0), c1 = corner(width / 2.0 + 1, height / 2.0);
  d.spacing_m_ = geo::distance_m(c0, c1);
  return d;
}

std::optional<double> Dem::elevation_m(const geo::LatLon& p) const {
  if (!geo::is_valid(p)) return std::nullopt;
  double x = p.lon_deg, y = p.lat_deg;
  {
    std::lock_guard lock(transforms_->mutex);
    if (!transforms_->to_crs->Transform(1, &x, &y)) return std::nullopt;
  }
  const auto& ig = inv_geotransform_;
  // Post centres at integer (col, row): GDAL's pixel space puts (0, 0) at the first post's corner.
  const double col = ig[0] + ig[1] * x + ig[2] * y - 0.5, row = ig[3] + ig[4] * x + ig[5] * y - 0.5;
  if (!std::isfinite(col) || !std::isfinite(row)) return std::nullopt;
  const int c0 = int(std::floor(col)), r0 = int(std::floor(row));
  if (c0 < 0 || r0 < 0 || c0 + 1 >= heights_.cols || r0 + 1 >= heights_.rows) return std::nullopt;
  const double fx = col - c0, fy = row - r0;
  double h = 0.0;
  for (int dr = 0; dr <= 1; ++dr)
    for (int dc = 0; dc <= 1; ++dc) {
      if (!valid_.at<uint8_t>(r0 + dr, c0 + dc)) return std::nullopt;
      h += (dc ? fx : 1 - fx) * (dr ? fy : 1 - fy) * heights_.at<float>(r0 + dr, c0 + dc);
    }
  return h;
}

std::string Dem::description() const {
  return path_ + " (" + std::to_string(heights_.cols) + "x" + std::to_string(heights_.rows) + " posts, " +
         std::to_string(spacing_m_).substr(0, 5) + " m)";
}

}  // namespace orthonav::maps
