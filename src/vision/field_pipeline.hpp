// The matching pipeline every dense backend shares: orthorectify, cut the window, turn both into a
// feature field (structure for the CPU backend, a network's dense descriptors for the learned one),
// correlate coarse-to-fine, verify with patches + RANSAC similarity, build the covariance.
#pragma once

#include <string>

#include "vision/cpu_matcher.hpp"

namespace orthonav::vision {

// A dense feature field: CV_32FC(n), zero where invalid, per-pixel vectors comparable by dot product.
struct FeatureField {
  cv::Mat data;
  cv::Mat valid;             // CV_8UC1
  double mean_weight = 0.0;  // mean structure strength in [0, 1] (used for the low-structure gate)
};

class FieldExtractor {
 public:
  virtual ~FieldExtractor() = default;
  // grey8: CV_8UC1 image at gsd_m ground metres per pixel; valid: CV_8UC1. False on failure
  // (the pipeline then reports kBackendError with `error`).
  virtual bool extract(const cv::Mat& grey8, const cv::Mat& valid, double gsd_m, FeatureField& out,
                       std::string& error) const = 0;
};

class StructureFieldExtractor final : public FieldExtractor {
 public:
  explicit StructureFieldExtractor(StructureOptions o) : o_(o) {}
  bool extract(const cv::Mat& grey8, const cv::Mat& valid, double gsd_m, FeatureField& out,
               std::string& error) const override;

 private:
  StructureOptions o_;
};

SatelliteFix run_field_pipeline(const MatchRequest& request, const maps::MapSource& map,
                                const CpuMatcherOptions& options, const FieldExtractor& extractor,
                                const std::string& backend_name);

}  // namespace orthonav::vision
