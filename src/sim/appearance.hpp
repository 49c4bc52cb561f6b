// Seasonal / multi-year appearance change of orthophoto imagery, so the camera sees "the same place
// another year and season" and tests face the cross-epoch matching problem (MATCHING_NOTES.md):
// colour, vegetation, sun and shadows, fine texture and some content change; structure persists.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

namespace orthonav::sim {

struct SeasonParams {
  double strength = 1.0;   // 0 = unchanged, 1 = strong change (typical of a different year and season)
  uint64_t seed = 1;
  double gsd_m = 0.5;      // ground metres per pixel of the image (scales every effect to the ground)
};

// Returns the changed image (CV_8UC3 BGR, same size). `valid` (CV_8UC1, may be empty) marks pixels
// with imagery; others are left as they are. Processed in row strips, so memory stays at about one
// extra copy of the image. Deterministic for a given seed and image.
cv::Mat apply_season(const cv::Mat& bgr, const cv::Mat& valid, const SeasonParams& params);

}  // namespace orthonav::sim
