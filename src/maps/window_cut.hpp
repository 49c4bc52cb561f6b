// Internal to orthonav_maps: cutting a MapSource window out of any raster grid, shared by the
// in-RAM GeoRaster and the tiled map so both resample the same way.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "maps/map_source.hpp"

namespace orthonav::maps::detail {

// Pixels of a source grid covering exactly the rectangle asked for (zeros / valid 0 where none).
struct SourcePixels {
  cv::Mat bgr;    // CV_8UC3
  cv::Mat valid;  // CV_8UC1
  std::int64_t source_px_read = 0;  // from resample(): source pixels read and filtered to make these
};

using ToPixelsFn = std::function<void(const std::vector<geo::LatLon>&, std::vector<cv::Point2d>&)>;
using ReadRectFn = std::function<SourcePixels(const cv::Rect&)>;
using PixelToLatLonFn = std::function<geo::LatLon(double u, double v)>;

// `source_gsd_m`: ground metres per source pixel; `extent`: the source grid's pixel rectangle.
MapWindow cut_window(const WindowRequest& request, double source_gsd_m, const cv::Rect& extent, const ToPixelsFn& to_pixels,
                     const ReadRectFn& read_rect);

// The general form: any output grid whose pixels map smoothly to lat/lon (a tangent-plane window,
// a web-mercator tile), at about out_gsd_m ground metres per pixel.
SourcePixels resample(cv::Size size, const PixelToLatLonFn& pixel_to_latlon, double out_gsd_m, double source_gsd_m,
                      const cv::Rect& extent, const ToPixelsFn& to_pixels, const ReadRectFn& read_rect);

}  // namespace orthonav::maps::detail
