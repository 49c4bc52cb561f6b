// track.png: the truth track and the estimates, coloured by error, over a north-up map crop.
#include <algorithm>
#include <cmath>
#include <numeric>

#include <opencv2/imgproc.hpp>

#include "maps/geo_raster.hpp"
#include "score/plots.hpp"

namespace orthonav::score::detail {

namespace {

constexpr int kMaxSidePx = 1200;
constexpr int kMinWidthPx = 720, kMinHeightPx = 480;  // room for the legend band and the title
constexpr double kMinExtentM = 200.0;
constexpr int kTitleBandPx = 58;

struct Extent {
  double min_e = 0, max_e = 0, min_n = 0, max_n = 0;
  void add(const Eigen::Vector2d& en) {
    min_e = std::min(min_e, en.x());
    max_e = std::max(max_e, en.x());
    min_n = std::min(min_n, en.y());
    max_n = std::max(max_n, en.y());
  }
  bool contains(const Eigen::Vector2d& en) const {
    return en.x() >= min_e && en.x() <= max_e && en.y() >= min_n && en.y() <= max_n;
  }
  Extent grown(double margin_m) const {
    return {min_e - margin_m, max_e + margin_m, min_n - margin_m, max_n + margin_m};
  }
};

// Plot centre and the north-up window request covering the track (and the estimates near it).
maps::WindowRequest plan_window(const Score& score, int& off_plot) {
  double min_lat = 90, max_lat = -90, min_lon = 180, max_lon = -180;
  for (const FrameError& f : score.per_frame) {
    min_lat = std::min(min_lat, f.truth.lat_deg);
    max_lat = std::max(max_lat, f.truth.lat_deg);
    min_lon = std::min(min_lon, f.truth.lon_deg);
    max_lon = std::max(max_lon, f.truth.lon_deg);
  }
  const geo::LatLon centre{(min_lat + max_lat) / 2, (min_lon + max_lon) / 2};
  const geo::LocalFrame frame({centre.lat_deg, centre.lon_deg, 0.0});
  auto en = [&](const geo::LatLon& p) {
    const Eigen::Vector3d enu = frame.to_enu({p.lat_deg, p.lon_deg, 0.0});
    return Eigen::Vector2d(enu.x(), enu.y());
  };
  Extent truth;
  for (const FrameError& f : score.per_frame) truth.add(en(f.truth));
  // A few wild estimates must not shrink the track to a dot; they are counted instead.
  const double diagonal_m = std::hypot(truth.max_e - truth.min_e, truth.max_n - truth.min_n);
  const Extent reach = truth.grown(std::max(kMinExtentM, 0.5 * diagonal_m));
  Extent all = truth;
  off_plot = 0;
  for (const FrameError& f : score.per_frame) {
    if (!f.has_estimate) continue;
    if (reach.contains(en(f.estimate)))
      all.add(en(f.estimate));
    else
      ++off_plot;
  }
  const double span_m = std::max({all.max_e - all.min_e, all.max_n - all.min_n, kMinExtentM});
  all = all.grown(std::max(0.06 * span_m, 20.0));
  const double width_m = std::max(all.max_e - all.min_e, kMinExtentM),
               height_m = std::max(all.max_n - all.min_n, kMinExtentM);

  maps::WindowRequest request;
  request.gsd_m = std::max(width_m, height_m) / kMaxSidePx;
  request.width_px = std::max(kMinWidthPx, static_cast<int>(std::ceil(width_m / request.gsd_m)));
  request.height_px = std::max(kMinHeightPx, static_cast<int>(std::ceil(height_m / request.gsd_m)));
  const geo::LatLonAlt middle = frame.from_enu({(all.min_e + all.max_e) / 2, (all.min_n + all.max_n) / 2, 0.0});
  request.center = {middle.lat_deg, middle.lon_deg};
  return request;
}

cv::Mat background(const maps::MapWindow& window, const maps::GeoRaster* map) {
  const cv::Size size(window.request.width_px, window.request.height_px);
  cv::Mat canvas(size, CV_8UC3, cv::Scalar(38, 38, 38));
  if (map) {
    const maps::MapWindow cut = map->window(window.request);
    if (cut.image.size() == size) {
      // Dimmed so that the coloured estimates stay the brightest thing in the picture.
      cv::Mat dimmed;
      cut.image.convertTo(dimmed, -1, 0.75, 0.0);
      dimmed.copyTo(canvas, cut.valid);
    }
    return canvas;
  }
  // No imagery: a faint 100 m-ish grid gives a sense of scale.
  const double step_m = nice_step(window.request.gsd_m * size.width, 8);
  const double step_px = step_m / window.request.gsd_m;
  const cv::Scalar grid(55, 55, 55);
  for (double u = std::fmod((size.width - 1) / 2.0, step_px); u < size.width; u += step_px)
    cv::line(canvas, {static_cast<int>(u), 0}, {static_cast<int>(u), size.height - 1}, grid, 1);
  for (double v = std::fmod((size.height - 1) / 2.0, step_px); v < size.height; v += step_px)
    cv::line(canvas, {0, static_cast<int>(v)}, {size.width - 1, static_cast<int>(v)}, grid, 1);
  return canvas;
}

constexpr int kShift = 3;  // sub-pixel drawing: coordinates in 1/8 px
cv::Point fixed_point(const Eigen::Vector2d& px) {
  return {static_cast<int>(std::lround(px.x() * (1 << kShift))), static_cast<int>(std::lround(px.y() * (1 << kShift)))};
}

void draw_truth(cv::Mat& canvas, const maps::MapWindow& window, const Score& score) {
  std::vector<cv::Point> line;
  for (const FrameError& f : score.per_frame) line.push_back(fixed_point(window.latlon_to_pixel(f.truth)));
  if (line.empty()) return;
  cv::polylines(canvas, line, false, cv::Scalar(0, 0, 0), 4, cv::LINE_AA, kShift);
  cv::polylines(canvas, line, false, cv::Scalar(255, 255, 255), 2, cv::LINE_AA, kShift);
  const Eigen::Vector2d start = window.latlon_to_pixel(score.per_frame.front().truth);
  cv::circle(canvas, fixed_point(start), 7 << kShift, cv::Scalar(0, 0, 0), 4, cv::LINE_AA, kShift);
  cv::circle(canvas, fixed_point(start), 7 << kShift, cv::Scalar(255, 255, 255), 2, cv::LINE_AA, kShift);
  put_text_halo(canvas, "start", {static_cast<int>(start.x()) + 11, static_cast<int>(start.y()) - 8}, 0.5);
}

void draw_estimates(cv::Mat& canvas, const maps::MapWindow& window, const Score& score) {
  std::vector<const FrameError*> estimated;
  for (const FrameError& f : score.per_frame)
    if (f.has_estimate) estimated.push_back(&f);
  // Worst on top, so that large errors are never hidden under good ones.
  std::stable_sort(estimated.begin(), estimated.end(),
                   [](const FrameError* a, const FrameError* b) { return a->error_m < b->error_m; });
  for (const FrameError* f : estimated) {
    const cv::Point p = fixed_point(window.latlon_to_pixel(f->estimate));
    cv::circle(canvas, p, 4 << kShift, error_colour(f->error_m), cv::FILLED, cv::LINE_AA, kShift);
    cv::circle(canvas, p, 4 << kShift, cv::Scalar(0, 0, 0), 1, cv::LINE_AA, kShift);
  }
}

constexpr int kLegendBandPx = 64;
const cv::Scalar kBandColour(28, 28, 28);

// The band under the map: what the marks mean, the headline figures, and the scale.
cv::Mat legend_band(int width_px, const Score& score, int off_plot, double gsd_m) {
  cv::Mat band(kLegendBandPx, width_px, CV_8UC3, kBandColour);
  const cv::Scalar ink(235, 235, 235), quiet(175, 175, 175);
  int x = 14;
  const int y = 25;
  cv::line(band, {x, y - 5}, {x + 22, y - 5}, cv::Scalar(0, 0, 0), 4, cv::LINE_AA);
  cv::line(band, {x, y - 5}, {x + 22, y - 5}, cv::Scalar(255, 255, 255), 2, cv::LINE_AA);
  put_text(band, "truth", {x + 30, y}, 0.5, ink);
  x += 34 + text_size("truth", 0.5).width + 18;
  put_text(band, "estimate:", {x, y}, 0.5, ink);
  x += text_size("estimate:", 0.5).width + 14;
  for (const auto& [label, error_m] : std::vector<std::pair<std::string, double>>{
           {"< 10 m", 5.0}, {"< 20 m", 15.0}, {"< 50 m", 30.0}, {">= 50 m", 60.0}}) {
    cv::circle(band, {x + 5, y - 5}, 5, error_colour(error_m), cv::FILLED, cv::LINE_AA);
    put_text(band, label, {x + 15, y}, 0.5, ink);
    x += 15 + text_size(label, 0.5).width + 16;
  }
  std::string figures = "median " + format_value(score.median_m, 1) + " m, within 20 m " +
                        format_value(100.0 * score.within_20m, 1) + " %, coverage " +
                        format_value(100.0 * score.coverage, 1) + " %";
  if (off_plot > 0) figures += "; " + std::to_string(off_plot) + " estimate(s) beyond this view";
  put_text(band, figures, {14, y + 26}, 0.45, quiet);

  const double bar_m = nice_floor(gsd_m * width_px / 4.0);  // at most a quarter of the width
  const int bar_px = static_cast<int>(std::lround(bar_m / gsd_m));
  const int x0 = width_px - 16 - bar_px, y0 = y + 14;
  cv::rectangle(band, {x0, y0}, {x0 + bar_px, y0 + 7}, cv::Scalar(0, 0, 0), cv::FILLED);
  cv::rectangle(band, {x0, y0}, {x0 + bar_px / 2, y0 + 7}, cv::Scalar(255, 255, 255), cv::FILLED);
  cv::rectangle(band, {x0, y0}, {x0 + bar_px, y0 + 7}, cv::Scalar(255, 255, 255), 1);
  const std::string label = distance_label(bar_m);
  put_text(band, label, {x0 + bar_px - text_size(label, 0.45).width, y0 - 8}, 0.45, ink);
  return band;
}

void draw_north_arrow(cv::Mat& canvas) {
  const cv::Point tip(canvas.cols - 30, 18), base(canvas.cols - 30, 50);
  shade_box(canvas, {tip.x - 18, tip.y - 10, 36, 66});
  cv::arrowedLine(canvas, base, tip, cv::Scalar(255, 255, 255), 2, cv::LINE_AA, 0, 0.3);
  put_text(canvas, "N", {tip.x - 7, base.y + 17}, 0.5, cv::Scalar(255, 255, 255), 2);
}

// Title band on top (headline and an attribution line), legend band below.
cv::Mat with_bands(const cv::Mat& plot, const std::string& title, const cv::Mat& legend) {
  const int title_px = title.empty() ? 0 : kTitleBandPx;
  cv::Mat out(title_px + plot.rows + legend.rows, plot.cols, CV_8UC3, kBandColour);
  plot.copyTo(out(cv::Rect(0, title_px, plot.cols, plot.rows)));
  if (!legend.empty()) legend.copyTo(out(cv::Rect(0, title_px + plot.rows, legend.cols, legend.rows)));
  if (title.empty()) return out;
  const auto [headline, attribution] = split_title(title);
  put_text(out, headline, {14, attribution.empty() ? 37 : 27}, 0.7, cv::Scalar(245, 245, 245), 2);
  if (!attribution.empty()) put_text(out, attribution, {14, 48}, 0.42, cv::Scalar(175, 175, 175));
  return out;
}

}  // namespace

cv::Mat draw_track(const Score& score, const maps::GeoRaster* map, const std::string& title) {
  if (score.per_frame.empty()) {
    cv::Mat empty(kMinHeightPx, kMinWidthPx, CV_8UC3, cv::Scalar(38, 38, 38));
    put_text(empty, "no frames with ground truth", {40, kMinHeightPx / 2}, 0.8, cv::Scalar(220, 220, 220), 2);
    return with_bands(empty, title, cv::Mat());
  }
  int off_plot = 0;
  maps::MapWindow window;
  window.request = plan_window(score, off_plot);
  cv::Mat canvas = background(window, map);
  draw_truth(canvas, window, score);
  draw_estimates(canvas, window, score);
  draw_north_arrow(canvas);
  return with_bands(canvas, title, legend_band(canvas.cols, score, off_plot, window.request.gsd_m));
}

}  // namespace orthonav::score::detail
