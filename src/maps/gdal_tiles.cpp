// Any GDAL raster as a tile pyramid: 256 px blocks read on demand, level k averaged 2^k x 2^k
// (GDAL uses the file's overviews where it has them), so a large GeoTIFF is never read whole.
#include <algorithm>
#include <cmath>
#include <mutex>

#include "maps/gdal_support.hpp"
#include "maps/tiled_map.hpp"

namespace orthonav::maps {

namespace {

class GdalTileProvider final : public TileProvider {
 public:
  GdalTileProvider(const std::string& path, const std::string& crs_if_missing) : path_(path) {
    ds_ = detail::open_dataset(path, "map");
    width_ = ds_->GetRasterXSize();
    height_ = ds_->GetRasterYSize();
    bands_ = ds_->GetRasterCount();
    gt_ = detail::geotransform_of(*ds_, path, "map");
    if (!GDALInvGeoTransform(gt_.data(), inv_gt_.data())) throw MapError("map '" + path + "': geotransform is not invertible");
    t_ = detail::transforms_of(*ds_, path, "map", crs_if_missing);
    const geo::LatLon c0 = detail::pixel_to_latlon(gt_, *t_, width_ / 2.0, height_ / 2.0);
    const geo::LatLon c1 = detail::pixel_to_latlon(gt_, *t_, width_ / 2.0 + 1.0, height_ / 2.0);
    const geo::LatLon c2 = detail::pixel_to_latlon(gt_, *t_, width_ / 2.0, height_ / 2.0 + 1.0);
    gsd0_ = std::sqrt(geo::distance_m(c0, c1) * geo::distance_m(c0, c2));
    if (!(gsd0_ > 0.0) || !std::isfinite(gsd0_)) throw MapError("map '" + path + "': degenerate pixel size");
    bounds_ = detail::raster_bounds(gt_, *t_, width_, height_);
    levels_ = 1;
    while (levels_ < 12 && (std::max(width_, height_) >> levels_) >= 128) ++levels_;
    accuracy_ce90_m_ = detail::stated_accuracy_of(*ds_, path);
  }
  std::optional<double> stated_accuracy_ce90_m() const override { return accuracy_ce90_m_; }

  std::string description() const override { return path_; }
  GeoBounds bounds() const override { return bounds_; }
  int level_count() const override { return levels_; }
  int tile_px() const override { return kTile; }
  double level_gsd_m(int level) const override { return gsd0_ * std::ldexp(1.0, level); }
  cv::Rect level_extent_px(int level) const override {
    // Coarser levels drop the last partial block of source pixels, so every level pixel is an
    // exact 2^k x 2^k average.
    return level == 0 ? cv::Rect(0, 0, width_, height_) : cv::Rect(0, 0, width_ >> level, height_ >> level);
  }

  void to_pixels(int level, const std::vector<geo::LatLon>& points, std::vector<cv::Point2d>& out) const override {
    std::vector<double> x(points.size()), y(points.size());
    for (size_t i = 0; i < points.size(); ++i) x[i] = points[i].lon_deg, y[i] = points[i].lat_deg;
    std::vector<int> ok(points.size(), 0);
    {
      std::lock_guard lock(t_->mutex);
      t_->to_crs->Transform(static_cast<int>(points.size()), x.data(), y.data(), nullptr, ok.data());
    }
    out.resize(points.size());
    const double s = std::ldexp(1.0, -level);
    const auto& ig = inv_gt_;
    for (size_t i = 0; i < points.size(); ++i) {
      if (!ok[i]) {
        out[i] = {std::nan(""), std::nan("")};
        continue;
      }
      // GDAL pixel space has (0,0) at the first pixel's top-left corner; OpenCV at its centre.
      out[i] = {(ig[0] + ig[1] * x[i] + ig[2] * y[i]) * s - 0.5, (ig[3] + ig[4] * x[i] + ig[5] * y[i]) * s - 0.5};
    }
  }

  std::optional<RawTile> read(const TileKey& key) const override {
    const cv::Rect tile_rect(key.x * kTile, key.y * kTile, kTile, kTile);
    const cv::Rect r = tile_rect & level_extent_px(key.level);
    if (key.level < 0 || key.level >= levels_ || r.area() <= 0) return std::nullopt;
    const int s = 1 << key.level;
    RawTile out;
    out.bgr = cv::Mat::zeros(kTile, kTile, CV_8UC3);
    out.valid = cv::Mat::zeros(kTile, kTile, CV_8UC1);
    GDALRasterIOExtraArg extra;
    INIT_RASTERIO_EXTRA_ARG(extra);
    extra.eResampleAlg = s > 1 ? GRIORA_Average : GRIORA_NearestNeighbour;
    const int colour_bands = bands_ >= 3 ? 3 : 1;
    std::vector<cv::Mat> planes;
    cv::Mat mask(r.height, r.width, CV_8UC1);
    {
      std::lock_guard lock(io_mutex_);
      for (int b = 0; b < colour_bands; ++b) {
        cv::Mat plane(r.height, r.width, CV_8UC1);
        if (ds_->GetRasterBand(b + 1)->RasterIO(GF_Read, r.x * s, r.y * s, r.width * s, r.height * s, plane.data, r.width,
                                                r.height, GDT_Byte, 0, 0, &extra) != CE_None) {
          throw MapError("map '" + path_ + "': read failed at level " + std::to_string(key.level) + " tile " +
                         std::to_string(key.x) + "," + std::to_string(key.y) + " (" + CPLGetLastErrorMsg() +
                         "); the file may be truncated or corrupt");
        }
        planes.push_back(plane);
      }
      extra.eResampleAlg = GRIORA_NearestNeighbour;
      if (ds_->GetRasterBand(1)->GetMaskBand()->RasterIO(GF_Read, r.x * s, r.y * s, r.width * s, r.height * s, mask.data,
                                                         r.width, r.height, GDT_Byte, 0, 0, &extra) != CE_None) {
        throw MapError("map '" + path_ + "': cannot read its nodata mask");
      }
    }
    if (cv::countNonZero(mask) == 0) return std::nullopt;
    cv::Mat bgr;
    if (colour_bands == 3) cv::merge(std::vector<cv::Mat>{planes[2], planes[1], planes[0]}, bgr);
    else cv::merge(std::vector<cv::Mat>{planes[0], planes[0], planes[0]}, bgr);
    const cv::Rect inner(r.tl() - tile_rect.tl(), r.size());
    bgr.copyTo(out.bgr(inner));
    cv::Mat valid = mask > 0;
    valid.copyTo(out.valid(inner));
    return out;
  }

 private:
  static constexpr int kTile = 256;
  std::string path_;
  detail::DatasetPtr ds_;
  mutable std::mutex io_mutex_;  // a GDAL dataset is not thread-safe
  int width_ = 0, height_ = 0, bands_ = 0, levels_ = 1;
  std::array<double, 6> gt_{}, inv_gt_{};
  std::shared_ptr<detail::CrsTransforms> t_;
  double gsd0_ = 0.0;
  GeoBounds bounds_;
  std::optional<double> accuracy_ce90_m_;
};

}  // namespace

std::shared_ptr<const TileProvider> open_gdal_tiles(const std::string& path, const std::string& crs_if_missing) {
  return std::make_shared<GdalTileProvider>(path, crs_if_missing);
}

}  // namespace orthonav::maps
