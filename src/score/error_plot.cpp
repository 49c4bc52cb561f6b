// error.png: horizontal error and the accuracy the estimator reported, against time.
#include <algorithm>
#include <cmath>
#include <set>

#include <opencv2/imgproc.hpp>

#include "score/plots.hpp"

namespace orthonav::score::detail {

namespace {

constexpr int kWidthPx = 1200, kHeightPx = 540;
constexpr int kLeftPx = 78, kRightPx = 24, kTopPx = 52, kBottomPx = 74;
const cv::Scalar kErrorColour(185, 95, 25);     // blue
const cv::Scalar kAccuracyColour(0, 140, 255);  // orange
const cv::Scalar kGapColour(215, 215, 250);     // pale red
const cv::Scalar kInk(40, 40, 40);

// Screen mapping of the plot area.
struct Axes {
  cv::Rect area;
  double t0_s, t1_s, y_max_m;
  double u(double t_s) const { return area.x + (t_s - t0_s) / (t1_s - t0_s) * (area.width - 1); }
  double v(double error_m) const {
    return area.y + area.height - 1 - std::min(error_m, y_max_m) / y_max_m * (area.height - 1);
  }
};

// The largest value, ignoring outliers beyond 4x the 95th percentile (0 when empty).
double robust_max(std::vector<double> values) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double p95 = values[static_cast<size_t>(0.95 * static_cast<double>(values.size() - 1))];
  return *(std::upper_bound(values.begin(), values.end(), 4.0 * p95) - 1);
}

// Top of the y axis: scaled to the error, the subject of the plot. Outliers are clipped (and marked), and so
// is a reported accuracy far above the error, so that neither flattens the error curve.
double y_axis_max_m(const Score& score) {
  std::vector<double> errors_m, accuracies_m;
  for (const FrameError& f : score.per_frame) {
    if (!f.has_estimate) continue;
    errors_m.push_back(f.error_m);
    accuracies_m.push_back(f.horiz_accuracy_m);
  }
  const double error_top_m = robust_max(errors_m);
  const double top_m =
      std::max({10.0, 1.05 * error_top_m, std::min(1.05 * robust_max(accuracies_m), 2.0 * error_top_m)});
  const double step = nice_step(top_m, 6);
  return std::ceil(top_m / step) * step;
}

void put_vertical_text(cv::Mat& image, const std::string& text, cv::Point centre, double scale) {
  const cv::Size size = text_size(text, scale);
  cv::Mat label(size.height + 10, size.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
  put_text(label, text, {2, size.height + 3}, scale, kInk);
  cv::rotate(label, label, cv::ROTATE_90_COUNTERCLOCKWISE);
  const cv::Rect at(centre.x - label.cols / 2, centre.y - label.rows / 2, label.cols, label.rows);
  if ((at & cv::Rect(0, 0, image.cols, image.rows)) == at) label.copyTo(image(at));
}

void draw_grid(cv::Mat& canvas, const Axes& ax) {
  const double t_step = nice_step(ax.t1_s - ax.t0_s, 10);
  for (double t = std::ceil(ax.t0_s / t_step) * t_step; t <= ax.t1_s + 1e-9; t += t_step) {
    const int u = static_cast<int>(std::lround(ax.u(t)));
    cv::line(canvas, {u, ax.area.y}, {u, ax.area.br().y}, cv::Scalar(232, 232, 232), 1);
    cv::line(canvas, {u, ax.area.br().y + 10}, {u, ax.area.br().y + 15}, kInk, 1);
    const std::string label = format_value(t, t_step < 1.0 ? 1 : 0);
    put_text(canvas, label, {u - text_size(label, 0.45).width / 2, ax.area.br().y + 32}, 0.45, kInk);
  }
  const double y_step = nice_step(ax.y_max_m, 6);
  for (double y = 0.0; y <= ax.y_max_m + 1e-9; y += y_step) {
    const int v = static_cast<int>(std::lround(ax.v(y)));
    cv::line(canvas, {ax.area.x, v}, {ax.area.br().x, v}, cv::Scalar(232, 232, 232), 1);
    cv::line(canvas, {ax.area.x - 5, v}, {ax.area.x, v}, kInk, 1);
    const std::string label = format_value(y, y_step < 1.0 ? 1 : 0);
    put_text(canvas, label, {ax.area.x - 9 - text_size(label, 0.45).width, v + 5}, 0.45, kInk);
  }
  // The thresholds the score counts against, dashed in the colour of the error band above each.
  for (const double threshold_m : {10.0, 20.0, 50.0}) {
    if (threshold_m >= ax.y_max_m) continue;
    const int v = static_cast<int>(std::lround(ax.v(threshold_m)));
    const cv::Scalar colour = error_colour(threshold_m + 1.0);
    for (int u = ax.area.x; u < ax.area.br().x; u += 12)
      cv::line(canvas, {u, v}, {std::min(u + 6, ax.area.br().x), v}, colour, 1);
  }
}

// Pale bands where the estimator gave nothing, and a strip under the axis for the anchoring source.
void draw_gaps_and_sources(cv::Mat& canvas, const Axes& ax, const Score& score) {
  const std::vector<FrameError>& frames = score.per_frame;
  for (size_t i = 0; i < frames.size(); ++i) {
    const double before_s = i > 0 ? (frames[i].t_s - frames[i - 1].t_s) / 2 : 0.0;
    const double after_s = i + 1 < frames.size() ? (frames[i + 1].t_s - frames[i].t_s) / 2 : 0.0;
    const int u0 = static_cast<int>(std::floor(ax.u(frames[i].t_s - before_s)));
    const int u1 = std::max(u0 + 1, static_cast<int>(std::ceil(ax.u(frames[i].t_s + after_s))));
    if (!frames[i].has_estimate)
      cv::rectangle(canvas, cv::Rect(u0, ax.area.y, u1 - u0, ax.area.height) & ax.area, kGapColour, cv::FILLED);
    const cv::Scalar strip = frames[i].has_estimate ? source_colour(frames[i].source) : kGapColour;
    cv::rectangle(canvas,
                  cv::Rect(u0, ax.area.br().y + 1, u1 - u0, 8) & cv::Rect(ax.area.x, 0, ax.area.width, canvas.rows),
                  strip, cv::FILLED);
  }
}

void draw_series(cv::Mat& canvas, const Axes& ax, const Score& score) {
  const std::vector<FrameError>& frames = score.per_frame;
  for (size_t i = 1; i < frames.size(); ++i) {
    if (!frames[i - 1].has_estimate || !frames[i].has_estimate) continue;  // gaps stay gaps
    const double u0 = ax.u(frames[i - 1].t_s), u1 = ax.u(frames[i].t_s);
    cv::line(canvas, cv::Point2d(u0, ax.v(frames[i - 1].horiz_accuracy_m)),
             cv::Point2d(u1, ax.v(frames[i].horiz_accuracy_m)), kAccuracyColour, 1, cv::LINE_AA);
    cv::line(canvas, cv::Point2d(u0, ax.v(frames[i - 1].error_m)), cv::Point2d(u1, ax.v(frames[i].error_m)),
             kErrorColour, 2, cv::LINE_AA);
  }
  for (const FrameError& f : frames) {
    if (!f.has_estimate) continue;
    const cv::Point2d p(ax.u(f.t_s), ax.v(f.error_m));
    if (f.error_m > ax.y_max_m) {  // clipped: a marker at the top edge
      const cv::Point tri[3] = {cv::Point2d(p.x, p.y - 1), cv::Point2d(p.x - 4, p.y + 6),
                                cv::Point2d(p.x + 4, p.y + 6)};
      cv::fillConvexPoly(canvas, tri, 3, error_colour(f.error_m), cv::LINE_AA);
    } else if (frames.size() <= 200) {
      cv::circle(canvas, p, 2, kErrorColour, cv::FILLED, cv::LINE_AA);
    }
  }
}

void draw_legend(cv::Mat& canvas, const Axes& ax, const Score& score) {
  std::vector<std::pair<std::string, cv::Scalar>> sources;
  std::set<std::string> seen;
  for (const FrameError& f : score.per_frame)
    if (f.has_estimate && seen.insert(f.source).second)
      sources.push_back({f.source.empty() ? "?" : f.source, source_colour(f.source)});
  const int rows = 3 + (sources.empty() ? 0 : 1);
  const int y0 = ax.area.y + 8, bottom_px = y0 + 22 * rows + 8;
  // Top right, unless the curves run through there more than through the top left.
  auto points_under = [&](int x_left) {
    int count = 0;
    for (const FrameError& f : score.per_frame) {
      const double u = ax.u(f.t_s);
      if (f.has_estimate && u >= x_left && u <= x_left + 242 &&
          std::min(ax.v(f.error_m), ax.v(f.horiz_accuracy_m)) <= bottom_px)
        ++count;
    }
    return count;
  };
  const int right = ax.area.br().x - 250, left = ax.area.x + 8;
  const int x0 = points_under(left) < points_under(right) ? left : right;
  cv::rectangle(canvas, cv::Rect(x0, y0, 242, 22 * rows + 8), cv::Scalar(255, 255, 255), cv::FILLED);
  cv::rectangle(canvas, cv::Rect(x0, y0, 242, 22 * rows + 8), cv::Scalar(200, 200, 200), 1);
  int y = y0 + 20;
  cv::line(canvas, {x0 + 10, y - 5}, {x0 + 34, y - 5}, kErrorColour, 2, cv::LINE_AA);
  put_text(canvas, "horizontal error", {x0 + 42, y}, 0.45, kInk);
  y += 22;
  cv::line(canvas, {x0 + 10, y - 5}, {x0 + 34, y - 5}, kAccuracyColour, 1, cv::LINE_AA);
  put_text(canvas, "reported accuracy", {x0 + 42, y}, 0.45, kInk);
  y += 22;
  cv::rectangle(canvas, cv::Rect(x0 + 10, y - 11, 24, 11), kGapColour, cv::FILLED);
  put_text(canvas, "no estimate", {x0 + 42, y}, 0.45, kInk);
  if (sources.empty()) return;
  y += 22;
  int x = x0 + 10;
  for (const auto& [name, colour] : sources) {
    cv::rectangle(canvas, cv::Rect(x, y - 11, 12, 11), colour, cv::FILLED);
    put_text(canvas, name, {x + 16, y}, 0.42, kInk);
    x += 24 + text_size(name, 0.42).width;
  }
}

}  // namespace

cv::Mat draw_error_plot(const Score& score, const std::string& title) {
  cv::Mat canvas(kHeightPx, kWidthPx, CV_8UC3, cv::Scalar(255, 255, 255));
  const std::string headline = split_title(title).first;
  put_text(canvas, headline.empty() ? "horizontal error" : headline + ": horizontal error", {kLeftPx, 32}, 0.65, kInk,
           2);
  Axes ax{cv::Rect(kLeftPx, kTopPx, kWidthPx - kLeftPx - kRightPx, kHeightPx - kTopPx - kBottomPx), 0.0, 1.0, 20.0};
  if (!score.per_frame.empty()) {
    ax.t0_s = score.per_frame.front().t_s;
    ax.t1_s = std::max(score.per_frame.back().t_s, ax.t0_s + 1.0);
  }
  ax.y_max_m = y_axis_max_m(score);
  draw_gaps_and_sources(canvas, ax, score);
  draw_grid(canvas, ax);
  draw_series(canvas, ax, score);
  cv::rectangle(canvas, ax.area, kInk, 1);
  draw_legend(canvas, ax, score);
  put_text(canvas, "time (s)", {ax.area.x + ax.area.width / 2 - 30, kHeightPx - 12}, 0.5, kInk);
  put_vertical_text(canvas, "error (m)", {22, ax.area.y + ax.area.height / 2}, 0.5);
  return canvas;
}

}  // namespace orthonav::score::detail
