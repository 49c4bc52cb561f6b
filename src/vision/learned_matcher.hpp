// Learned-matcher backend: the same SatelliteMatcher API, with the structure field replaced by a
// network's dense descriptors (ONNX through OpenCV DNN; TensorRT where built with it). Orthorectifying,
// the search window, correlation, patch verification and the covariance are the CPU backend's.
//
// Model I/O contract (docs/learned_matcher.md has the full text):
//   input  0  "image"       float32 [1, 1, H, W], grey in [0, 1], north-up ground image; H, W are
//                           multiples of `input_multiple` (the backend pads with zeros and crops back)
//   output 0  descriptors   float32 [1, C, H/s, W/s], s in {1, 2, 4, 8}, C <= 256; compared by dot
//                           product (the backend L2-normalises each location)
//   output 1  (optional)    float32 [1, 1, H/s, W/s] confidence in [0, 1]; weights the descriptors
//   The same network runs on the camera orthophoto and on the map window, at the same ground resolution.
#pragma once

#include <memory>
#include <string>

#include "vision/cpu_matcher.hpp"

namespace orthonav::vision {

struct LearnedMatcherOptions {
  std::string model_path;
  int input_multiple = 8;
  // Run the network through OpenCV's CUDA backend when this OpenCV has one (Jetson builds); else CPU.
  bool prefer_cuda = false;
  // Gates and resolution; the score gates are model-specific and must be re-measured for each model
  // (the defaults are the structure backend's).
  CpuMatcherOptions pipeline;
};

class OnnxDenseMatcher final : public SatelliteMatcher {
 public:
  // Never throws: a model that cannot be loaded leaves the backend unusable (every match then
  // returns kBackendError with the loader's message).
  explicit OnnxDenseMatcher(LearnedMatcherOptions options);
  ~OnnxDenseMatcher() override;
  bool loaded() const;
  const std::string& load_error() const { return load_error_; }
  std::string name() const override { return "onnx-dense"; }
  SatelliteFix match(const MatchRequest& request, const maps::MapSource& map) override;

 private:
  class Extractor;
  LearnedMatcherOptions o_;
  std::unique_ptr<Extractor> extractor_;
  std::string load_error_;
};

// True when this build has the TensorRT engine backend (CMake found TensorRT).
bool tensorrt_available();

}  // namespace orthonav::vision
