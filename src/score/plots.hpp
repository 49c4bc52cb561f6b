// Internal to the score library: the report's two pictures and the drawing helpers they share
// (OpenCV only, so the report needs no plotting stack).
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "score/score.hpp"

namespace orthonav::score::detail {

// Truth track and estimates coloured by error over a north-up crop of `map` (may be null).
cv::Mat draw_track(const Score& score, const maps::GeoRaster* map, const std::string& title);
// Horizontal error and reported accuracy against time, with gaps and the anchoring source.
cv::Mat draw_error_plot(const Score& score, const std::string& title);

// Shared style.
cv::Scalar error_colour(double error_m);  // green < 10 m, yellow < 20, orange < 50, red beyond
cv::Scalar source_colour(const std::string& source);
// A 1, 2 or 5 times a power of ten near range / target_count.
double nice_step(double range, int target_count);
// The largest 1, 2 or 5 times a power of ten not above `value`.
double nice_floor(double value);
std::string format_value(double value, int decimals);
std::string distance_label(double metres);
// Title's first line and the rest (an attribution line, say), split at the first '\n'.
std::pair<std::string, std::string> split_title(const std::string& title);
void put_text(cv::Mat& image, const std::string& text, cv::Point origin, double scale, const cv::Scalar& colour,
              int thickness = 1);
// Text readable over imagery: a dark halo under a light glyph.
void put_text_halo(cv::Mat& image, const std::string& text, cv::Point origin, double scale,
                   const cv::Scalar& colour = cv::Scalar(255, 255, 255));
cv::Size text_size(const std::string& text, double scale, int thickness = 1);
// A translucent dark box, for legends over imagery.
void shade_box(cv::Mat& image, const cv::Rect& box, double opacity = 0.65);

}  // namespace orthonav::score::detail
