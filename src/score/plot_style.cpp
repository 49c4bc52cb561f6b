#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "score/plots.hpp"

namespace orthonav::score::detail {

namespace {
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
}

cv::Scalar error_colour(double error_m) {
  if (error_m < 10.0) return {60, 200, 60};
  if (error_m < 20.0) return {0, 225, 255};
  if (error_m < 50.0) return {0, 140, 255};
  return {50, 40, 230};
}

cv::Scalar source_colour(const std::string& source) {
  if (source == "sat") return {70, 175, 60};
  if (source == "hint") return {180, 90, 170};
  if (source == "init") return {215, 215, 215};
  if (source == "dr") return {140, 140, 140};
  if (source == "vo") return {205, 150, 60};
  if (source == "imu") return {95, 95, 95};
  return {170, 210, 230};
}

double nice_step(double range, int target_count) {
  if (!(range > 0.0) || target_count < 1) return 1.0;
  const double raw = range / target_count;
  const double power = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double m : {1.0, 2.0, 5.0})
    if (m * power >= raw) return m * power;
  return 10.0 * power;
}

double nice_floor(double value) {
  if (!(value > 0.0)) return 1.0;
  const double power = std::pow(10.0, std::floor(std::log10(value)));
  for (const double m : {5.0, 2.0})
    if (m * power <= value) return m * power;
  return power;
}

std::string format_value(double value, int decimals) {
  char text[64];
  std::snprintf(text, sizeof text, "%.*f", decimals, value);
  return text;
}

std::string distance_label(double metres) {
  if (metres >= 1000.0) return format_value(metres / 1000.0, std::fmod(metres, 1000.0) == 0.0 ? 0 : 1) + " km";
  return format_value(metres, metres < 1.0 ? 2 : 0) + " m";
}

std::pair<std::string, std::string> split_title(const std::string& title) {
  const size_t newline = title.find('\n');
  if (newline == std::string::npos) return {title, ""};
  return {title.substr(0, newline), title.substr(newline + 1)};
}

void put_text(cv::Mat& image, const std::string& text, cv::Point origin, double scale, const cv::Scalar& colour,
              int thickness) {
  cv::putText(image, text, origin, kFont, scale, colour, thickness, cv::LINE_AA);
}

void put_text_halo(cv::Mat& image, const std::string& text, cv::Point origin, double scale, const cv::Scalar& colour) {
  cv::putText(image, text, origin, kFont, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
  cv::putText(image, text, origin, kFont, scale, colour, 1, cv::LINE_AA);
}

cv::Size text_size(const std::string& text, double scale, int thickness) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, thickness, &baseline);
}

void shade_box(cv::Mat& image, const cv::Rect& box, double opacity) {
  const cv::Rect clipped = box & cv::Rect(0, 0, image.cols, image.rows);
  if (clipped.empty()) return;
  cv::Mat roi = image(clipped);
  cv::Mat dark(roi.size(), roi.type(), cv::Scalar(20, 20, 20));
  cv::addWeighted(roi, 1.0 - opacity, dark, opacity, 0.0, roi);
}

}  // namespace orthonav::score::detail
