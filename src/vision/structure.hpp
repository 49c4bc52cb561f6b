// Structure images for cross-season matching and the correlation machinery on them. What survives
// years and seasons is where edges are and which way they run (roads, field boundaries, shores), not
// brightness or colour, and edge polarity flips with crop and water: so the representation is the
// doubled-angle gradient orientation, weighted by a saturating, contrast-normalised edge strength.
#pragma once

#include <algorithm>

#include <opencv2/core.hpp>

namespace orthonav::vision {

struct StructureOptions {
  double blur_sigma_px = 1.0;   // pre-smoothing before gradients (noise, JPEG, resampling)
  double eps_rel = 0.6;         // saturation knee relative to the mean edge strength
  int local_norm_px = 0;        // > 0: normalise edge strength over this box instead of globally
  int border_erode_px = 2;      // drop gradients next to invalid pixels (artificial edges)
};

// CV_32FC2 field w * (cos 2θ, sin 2θ), zero where invalid; `mean_weight` gets mean w over valid pixels.
// `valid` may be empty (all valid).
cv::Mat orientation_field(const cv::Mat& grey8, const cv::Mat& valid, const StructureOptions& options,
                          double* mean_weight = nullptr, cv::Mat* valid_out = nullptr);

// Normalised correlation of a (masked) 2-channel template over a 2-channel search image:
// score(x, y) = <T, S(x, y)> / sqrt(|T|^2 * |S(x, y) under the template mask|^2), in [-1, 1].
// overlap(x, y) = fraction of the template's valid pixels that land on valid search pixels.
// Both outputs have size (S - T + 1).
void masked_field_correlation(const cv::Mat& search_field, const cv::Mat& search_valid, const cv::Mat& templ_field,
                              const cv::Mat& templ_valid, cv::Mat& score, cv::Mat& overlap);

struct PeakInfo {
  cv::Point2d location;  // subpixel, in score-map pixels
  double score = 0.0;
  double second_score = -1.0;  // best outside the exclusion radius
  double mean = 0.0, stddev = 0.0;  // of the surface outside the exclusion radius
  double uniqueness() const { return score > mean ? (score - std::max(second_score, mean)) / (score - mean) : 0.0; }
  double psr() const { return stddev > 0 ? (score - mean) / stddev : 0.0; }
};

// Best peak where overlap >= min_overlap, with the runner-up outside exclusion_px.
// Returns false when no position qualifies.
bool find_peak(const cv::Mat& score, const cv::Mat& overlap, double min_overlap, int exclusion_px, PeakInfo& peak);

}  // namespace orthonav::vision
