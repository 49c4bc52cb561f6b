#include <opencv2/imgproc.hpp>

#include <cmath>

#include "maps/geo_raster.hpp"
#include "maps/window_cut.hpp"

namespace orthonav::maps {

namespace {
// Unit vectors (east, north) of the window's right and up axes.
void window_axes(double up_bearing_rad, Eigen::Vector2d& right, Eigen::Vector2d& up) {
  up = {std::sin(up_bearing_rad), std::cos(up_bearing_rad)};
  right = {std::cos(up_bearing_rad), -std::sin(up_bearing_rad)};
}
}  // namespace

Eigen::Vector2d MapWindow::pixel_to_en_m(double u, double v) const {
  Eigen::Vector2d right, up;
  window_axes(request.up_bearing_rad, right, up);
  const double cu = (request.width_px - 1) / 2.0, cv_ = (request.height_px - 1) / 2.0;
  return (u - cu) * request.gsd_m * right + (cv_ - v) * request.gsd_m * up;
}

Eigen::Vector2d MapWindow::en_m_to_pixel(const Eigen::Vector2d& en_m) const {
  Eigen::Vector2d right, up;
  window_axes(request.up_bearing_rad, right, up);
  const double cu = (request.width_px - 1) / 2.0, cv_ = (request.height_px - 1) / 2.0;
  return {cu + en_m.dot(right) / request.gsd_m, cv_ - en_m.dot(up) / request.gsd_m};
}

geo::LatLon MapWindow::pixel_to_latlon(double u, double v) const {
  const geo::LocalFrame frame({request.center.lat_deg, request.center.lon_deg, 0.0});
  const Eigen::Vector2d en = pixel_to_en_m(u, v);
  const geo::LatLonAlt p = frame.from_enu({en.x(), en.y(), 0.0});
  return {p.lat_deg, p.lon_deg};
}

Eigen::Vector2d MapWindow::latlon_to_pixel(const geo::LatLon& p) const {
  const geo::LocalFrame frame({request.center.lat_deg, request.center.lon_deg, 0.0});
  const Eigen::Vector3d enu = frame.to_enu({p.lat_deg, p.lon_deg, 0.0});
  return en_m_to_pixel({enu.x(), enu.y()});
}

MapWindow GeoRaster::window(const WindowRequest& req) const {
  const cv::Rect extent(0, 0, image_.cols, image_.rows);
  return detail::cut_window(
      req, gsd_m_, extent, [this](const std::vector<geo::LatLon>& p, std::vector<cv::Point2d>& out) { pixels_at(p, out); },
      [this](const cv::Rect& r) { return detail::SourcePixels{image_(r), valid_(r)}; });
}

namespace detail {

MapWindow cut_window(const WindowRequest& req, double source_gsd_m, const cv::Rect& extent, const ToPixelsFn& to_pixels,
                     const ReadRectFn& read_rect) {
  MapWindow w;
  w.request = req;
  const int width = std::max(1, req.width_px), height = std::max(1, req.height_px);
  w.request.width_px = width;
  w.request.height_px = height;
  if (!geo::is_valid(req.center) || !(req.gsd_m > 0.0) || !std::isfinite(req.up_bearing_rad)) {
    w.image = cv::Mat::zeros(height, width, CV_8UC3);
    w.valid = cv::Mat::zeros(height, width, CV_8UC1);
    return w;
  }
  const geo::LocalFrame frame({req.center.lat_deg, req.center.lon_deg, 0.0});
  SourcePixels out = resample(
      cv::Size(width, height),
      [&](double u, double v) {
        const Eigen::Vector2d en = w.pixel_to_en_m(u, v);
        const geo::LatLonAlt p = frame.from_enu({en.x(), en.y(), 0.0});
        return geo::LatLon{p.lat_deg, p.lon_deg};
      },
      req.gsd_m, source_gsd_m, extent, to_pixels, read_rect);
  w.image = out.bgr;
  w.valid = out.valid;
  w.source_px_read = out.source_px_read;
  w.valid_fraction = cv::countNonZero(w.valid) / static_cast<double>(width * height);
  return w;
}

SourcePixels resample(cv::Size size, const PixelToLatLonFn& pixel_to_latlon, double out_gsd_m, double source_gsd_m,
                      const cv::Rect& extent, const ToPixelsFn& to_pixels, const ReadRectFn& read_rect) {
  const int width = size.width, height = size.height;
  SourcePixels w{cv::Mat::zeros(height, width, CV_8UC3), cv::Mat::zeros(height, width, CV_8UC1)};
  // Exact reprojection on a coarse grid, bilinear in between: the tangent-plane-to-raster map is
  // smooth, so a 16 px grid keeps the interpolation error far below a pixel.
  constexpr int kStep = 16;
  const int gw = (width + kStep - 1) / kStep + 1, gh = (height + kStep - 1) / kStep + 1;
  std::vector<geo::LatLon> pts;
  pts.reserve(static_cast<size_t>(gw * gh));
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) pts.push_back(pixel_to_latlon(i * kStep, j * kStep));
  std::vector<cv::Point2d> src;
  to_pixels(pts, src);
  // Only the part of the source under the window is touched, so big maps stay cheap.
  double min_x = 1e18, min_y = 1e18, max_x = -1e18, max_y = -1e18;
  for (const auto& s : src) {
    if (!std::isfinite(s.x) || !std::isfinite(s.y)) continue;
    min_x = std::min(min_x, s.x), max_x = std::max(max_x, s.x);
    min_y = std::min(min_y, s.y), max_y = std::max(max_y, s.y);
  }
  if (min_x > max_x || min_y > max_y) return w;
  const double ratio = out_gsd_m / source_gsd_m;
  const int pad = static_cast<int>(std::ceil(ratio)) + 2;
  const cv::Rect roi = cv::Rect(cv::Point(static_cast<int>(std::floor(min_x)) - pad, static_cast<int>(std::floor(min_y)) - pad),
                                cv::Point(static_cast<int>(std::ceil(max_x)) + pad, static_cast<int>(std::ceil(max_y)) + pad)) &
                       extent;
  if (roi.area() <= 0) return w;

  // Source grid relative to the ROI, in double before the float conversion: tile grids have
  // pixel coordinates near 1e8, where a float keeps only ~8 px.
  cv::Mat grid(gh, gw, CV_32FC2);
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) {
      const cv::Point2d& s = src[static_cast<size_t>(j * gw + i)];
      grid.at<cv::Vec2f>(j, i) = std::isfinite(s.x) && std::isfinite(s.y)
                                     ? cv::Vec2f(static_cast<float>(s.x - roi.x), static_cast<float>(s.y - roi.y))
                                     : cv::Vec2f(-1e6f, -1e6f);
    }
  cv::Mat map_xy(height, width, CV_32FC2);
  for (int v = 0; v < height; ++v) {
    const double gy = double(v) / kStep;
    const int j0 = std::min(static_cast<int>(gy), gh - 2);
    const float fy = static_cast<float>(gy - j0);
    for (int u = 0; u < width; ++u) {
      const double gx = double(u) / kStep;
      const int i0 = std::min(static_cast<int>(gx), gw - 2);
      const float fx = static_cast<float>(gx - i0);
      const cv::Vec2f a = grid.at<cv::Vec2f>(j0, i0), b = grid.at<cv::Vec2f>(j0, i0 + 1);
      const cv::Vec2f c = grid.at<cv::Vec2f>(j0 + 1, i0), d = grid.at<cv::Vec2f>(j0 + 1, i0 + 1);
      map_xy.at<cv::Vec2f>(v, u) = (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy;
    }
  }
  // Downsampling windows are pre-filtered so they look like an image taken at that resolution.
  // The source is read with a margin of half the kernel, so the blur sees the same neighbours
  // whether it comes from one raster in RAM or from a mosaic of tiles; it writes into a fresh
  // buffer, so a const map stays bit-identical however many windows are cut from it.
  const int blur_k = ratio > 1.5 ? (static_cast<int>(std::lround(ratio)) | 1) : 0;
  const int margin = blur_k / 2 + 1;
  const cv::Rect read = blur_k ? (cv::Rect(roi.x - margin, roi.y - margin, roi.width + 2 * margin, roi.height + 2 * margin) & extent)
                               : roi;
  const SourcePixels px = read_rect(read);
  const cv::Rect inner(roi.tl() - read.tl(), roi.size());
  cv::Mat source;
  if (blur_k) {
    cv::Mat blurred;
    cv::blur(px.bgr, blurred, cv::Size(blur_k, blur_k));
    source = blurred(inner);
  } else {
    source = px.bgr(inner);
  }
  cv::remap(source, w.bgr, map_xy, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  cv::remap(px.valid(inner), w.valid, map_xy, cv::noArray(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  w.source_px_read = std::int64_t(read.area());
  return w;
}

}  // namespace detail

}  // namespace orthonav::maps
