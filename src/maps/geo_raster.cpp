#include "maps/geo_raster.hpp"

#include "maps/gdal_support.hpp"

#include <algorithm>
#include <cmath>
#include <mutex>

#include "geo/geo.hpp"

namespace orthonav::maps {

GeoRaster GeoRaster::open(const std::string& path, const RasterOpenOptions& options) {
  const detail::DatasetPtr ds = detail::open_dataset(path, "map");
  const int bands = ds->GetRasterCount();
  const int width = ds->GetRasterXSize();
  const int height = ds->GetRasterYSize();

  GeoRaster r;
  r.path_ = path;
  const std::array<double, 6> gt = detail::geotransform_of(*ds, path, "map");
  auto t = detail::transforms_of(*ds, path, "map", options.crs_if_missing);
  r.transforms_ = t;

  // Native ground resolution at the centre, measured geodesically across one pixel.
  auto corner_latlon = [&](double col, double row) { return detail::pixel_to_latlon(gt, *t, col, row); };
  const geo::LatLon c0 = corner_latlon(width / 2.0, height / 2.0);
  const geo::LatLon c1 = corner_latlon(width / 2.0 + 1.0, height / 2.0);
  const geo::LatLon c2 = corner_latlon(width / 2.0, height / 2.0 + 1.0);
  const double native_gsd = std::sqrt(geo::distance_m(c0, c1) * geo::distance_m(c0, c2));
  if (!(native_gsd > 0.0) || !std::isfinite(native_gsd)) throw MapError("map '" + path + "': degenerate pixel size");

  // Decimate on read when asked for a coarser resolution (GDAL averages).
  double scale = 1.0;
  if (options.target_gsd_m > native_gsd * 1.01) scale = native_gsd / options.target_gsd_m;
  const int out_w = std::max(1, static_cast<int>(std::lround(width * scale)));
  const int out_h = std::max(1, static_cast<int>(std::lround(height * scale)));
  const double sx = static_cast<double>(width) / out_w;
  const double sy = static_cast<double>(height) / out_h;
  r.geotransform_ = {gt[0], gt[1] * sx, gt[2] * sy, gt[3], gt[4] * sx, gt[5] * sy};
  if (!GDALInvGeoTransform(r.geotransform_.data(), r.inv_geotransform_.data())) {
    throw MapError("map '" + path + "': geotransform is not invertible");
  }
  r.gsd_m_ = native_gsd * std::sqrt(sx * sy);
  r.accuracy_ce90_m_ = detail::stated_accuracy_of(*ds, path);

  GDALRasterIOExtraArg extra;
  INIT_RASTERIO_EXTRA_ARG(extra);
  extra.eResampleAlg = scale < 1.0 ? GRIORA_Average : GRIORA_NearestNeighbour;

  // Bands 1-3 as R,G,B (a 4th NIR or alpha band is ignored); one band is grey.
  const int colour_bands = bands >= 3 ? 3 : 1;
  std::vector<cv::Mat> planes;
  for (int b = 0; b < colour_bands; ++b) {
    cv::Mat plane(out_h, out_w, CV_8UC1);
    GDALRasterBand* band = ds->GetRasterBand(b + 1);
    if (band->RasterIO(GF_Read, 0, 0, width, height, plane.data, out_w, out_h, GDT_Byte, 0, 0, &extra) != CE_None) {
      throw MapError("map '" + path + "': read failed on band " + std::to_string(b + 1) + " (" + CPLGetLastErrorMsg() +
                     "); the file may be truncated or corrupt");
    }
    planes.push_back(plane);
  }
  if (colour_bands == 3) {
    cv::merge(std::vector<cv::Mat>{planes[2], planes[1], planes[0]}, r.image_);
  } else {
    cv::merge(std::vector<cv::Mat>{planes[0], planes[0], planes[0]}, r.image_);
  }

  // The mask band covers nodata values, alpha bands and internal masks alike.
  cv::Mat mask(out_h, out_w, CV_8UC1);
  GDALRasterBand* mask_band = ds->GetRasterBand(1)->GetMaskBand();
  extra.eResampleAlg = GRIORA_NearestNeighbour;
  if (mask_band->RasterIO(GF_Read, 0, 0, width, height, mask.data, out_w, out_h, GDT_Byte, 0, 0, &extra) != CE_None) {
    throw MapError("map '" + path + "': cannot read its nodata mask");
  }
  r.valid_ = mask > 0;

  r.bounds_ = detail::raster_bounds(gt, *t, width, height);
  return r;
}

GeoRaster GeoRaster::with_image(const cv::Mat& image_bgr) const {
  if (image_bgr.size() != image_.size() || image_bgr.type() != CV_8UC3) {
    throw MapError("map '" + path_ + "': replacement image must be CV_8UC3 of the same size");
  }
  GeoRaster r = *this;
  r.image_ = image_bgr;
  return r;
}

std::string GeoRaster::crs_wkt() const {
  char* wkt = nullptr;
  transforms_->crs.exportToWkt(&wkt);
  std::string out = wkt ? wkt : "";
  CPLFree(wkt);
  return out;
}

std::string GeoRaster::description() const {
  return path_ + " (" + std::to_string(image_.cols) + "x" + std::to_string(image_.rows) + " px, " +
         std::to_string(gsd_m_).substr(0, 5) + " m/px)";
}

void GeoRaster::pixels_at(const std::vector<geo::LatLon>& points, std::vector<cv::Point2d>& out) const {
  std::vector<double> x(points.size()), y(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    x[i] = points[i].lon_deg;
    y[i] = points[i].lat_deg;
  }
  std::vector<int> ok(points.size(), 0);
  {
    std::lock_guard lock(transforms_->mutex);
    transforms_->to_crs->Transform(static_cast<int>(points.size()), x.data(), y.data(), nullptr, ok.data());
  }
  out.resize(points.size());
  const auto& ig = inv_geotransform_;
  for (size_t i = 0; i < points.size(); ++i) {
    if (!ok[i]) {
      out[i] = {std::nan(""), std::nan("")};
      continue;
    }
    // GDAL pixel space puts (0,0) at the top-left corner of the first pixel: shift by half a pixel.
    out[i] = {ig[0] + ig[1] * x[i] + ig[2] * y[i] - 0.5, ig[3] + ig[4] * x[i] + ig[5] * y[i] - 0.5};
  }
}

cv::Point2d GeoRaster::pixel_at(const geo::LatLon& p) const {
  std::vector<cv::Point2d> out;
  pixels_at({p}, out);
  return out[0];
}

geo::LatLon GeoRaster::latlon_at(const cv::Point2d& px) const {
  const auto& g = geotransform_;
  double x = g[0] + (px.x + 0.5) * g[1] + (px.y + 0.5) * g[2];
  double y = g[3] + (px.x + 0.5) * g[4] + (px.y + 0.5) * g[5];
  std::lock_guard lock(transforms_->mutex);
  if (!transforms_->to_wgs84->Transform(1, &x, &y)) return {std::nan(""), std::nan("")};
  return {y, x};
}

bool GeoRaster::valid_at_pixel(const cv::Point2d& px) const {
  if (!std::isfinite(px.x) || !std::isfinite(px.y)) return false;
  const int c = static_cast<int>(std::lround(px.x));
  const int r = static_cast<int>(std::lround(px.y));
  if (c < 0 || r < 0 || c >= valid_.cols || r >= valid_.rows) return false;
  return valid_.at<uint8_t>(r, c) != 0;
}

}  // namespace orthonav::maps
