#include "vision/learned_matcher.hpp"

#include <opencv2/dnn.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <mutex>

#include "vision/field_pipeline.hpp"

namespace orthonav::vision {

class OnnxDenseMatcher::Extractor final : public FieldExtractor {
 public:
  Extractor(cv::dnn::Net net, int multiple) : net_(std::move(net)), multiple_(std::max(1, multiple)) {}

  bool extract(const cv::Mat& grey8, const cv::Mat& valid, double /*gsd_m*/, FeatureField& out,
               std::string& error) const override {
    out = FeatureField{};
    if (grey8.empty() || grey8.type() != CV_8UC1) return error = "no image", false;
    const int h = grey8.rows, w = grey8.cols;
    const int hp = (h + multiple_ - 1) / multiple_ * multiple_, wp = (w + multiple_ - 1) / multiple_ * multiple_;
    cv::Mat f;
    grey8.convertTo(f, CV_32F, 1.0 / 255.0);
    cv::copyMakeBorder(f, f, 0, hp - h, 0, wp - w, cv::BORDER_CONSTANT, cv::Scalar(0));
    std::vector<cv::Mat> outs;
    {
      std::lock_guard<std::mutex> lock(mu_);
      net_.setInput(cv::dnn::blobFromImage(f));
      net_.forward(outs, net_.getUnconnectedOutLayersNames());
    }
    if (outs.empty() || outs[0].dims != 4 || outs[0].size[0] != 1) return error = "model output is not [1,C,h,w]", false;
    const int c = outs[0].size[1], oh = outs[0].size[2], ow = outs[0].size[3];
    if (c < 1 || c > 256 || oh < 1 || ow < 1 || hp % oh != 0 || wp % ow != 0 || hp / oh != wp / ow)
      return error = "model output shape breaks the contract", false;
    // Descriptors back at the input resolution, so the pipeline's geometry stays in image pixels.
    auto plane = [&](const cv::Mat& blob, int ch) {
      cv::Mat p(oh, ow, CV_32F, const_cast<float*>(blob.ptr<float>(0, ch)));
      cv::Mat up;
      if (oh != hp) cv::resize(p, up, cv::Size(wp, hp), 0, 0, cv::INTER_LINEAR);
      else up = p.clone();
      return cv::Mat(up(cv::Rect(0, 0, w, h)).clone());
    };
    std::vector<cv::Mat> planes(static_cast<size_t>(c));
    cv::Mat norm2 = cv::Mat::zeros(h, w, CV_32F);
    for (int k = 0; k < c; ++k) {
      planes[size_t(k)] = plane(outs[0], k);
      norm2 += planes[size_t(k)].mul(planes[size_t(k)]);
    }
    cv::Mat inv;
    cv::sqrt(norm2, inv);
    inv = 1.0 / (inv + 1e-6f);
    cv::Mat v = valid.empty() ? cv::Mat(h, w, CV_8UC1, cv::Scalar(255)) : cv::Mat(valid > 0);
    cv::erode(v, v, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5)), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT,
              cv::Scalar(0));
    cv::Mat weight = inv;
    double mean_w = 0;
    if (outs.size() > 1 && outs[1].dims == 4 && outs[1].size[1] == 1 && outs[1].size[2] == oh && outs[1].size[3] == ow) {
      cv::Mat conf = cv::min(cv::max(plane(outs[1], 0), 0.0), 1.0);
      weight = inv.mul(conf);
      mean_w = cv::mean(conf, v)[0];
    } else {
      // No confidence head: the structure measure keeps the low-structure gate meaningful.
      orientation_field(grey8, valid, StructureOptions{}, &mean_w);
    }
    for (auto& p : planes) {
      p = p.mul(weight);
      p.setTo(0, ~v);
    }
    cv::merge(planes, out.data);
    out.valid = v;
    out.mean_weight = mean_w;
    return true;
  }

 private:
  mutable cv::dnn::Net net_;
  mutable std::mutex mu_;
  int multiple_;
};

OnnxDenseMatcher::OnnxDenseMatcher(LearnedMatcherOptions options) : o_(std::move(options)) {
  try {
    if (o_.model_path.empty() || !std::filesystem::is_regular_file(o_.model_path)) {
      load_error_ = "model file not found: '" + o_.model_path + "'";
      return;
    }
    cv::dnn::Net net = cv::dnn::readNetFromONNX(o_.model_path);
    if (net.empty()) {
      load_error_ = "OpenCV DNN could not load '" + o_.model_path + "'";
      return;
    }
    if (o_.prefer_cuda) {
      net.setPreferableBackend(cv::dnn::DNN_BACKEND_CUDA);
      net.setPreferableTarget(cv::dnn::DNN_TARGET_CUDA);
    }
    extractor_ = std::make_unique<Extractor>(std::move(net), o_.input_multiple);
  } catch (const std::exception& e) {
    load_error_ = std::string("model '") + o_.model_path + "': " + e.what();
  }
}

OnnxDenseMatcher::~OnnxDenseMatcher() = default;

bool OnnxDenseMatcher::loaded() const { return extractor_ != nullptr; }

SatelliteFix OnnxDenseMatcher::match(const MatchRequest& request, const maps::MapSource& map) {
  SatelliteFix f;
  f.t_frame_s = request.t_frame_s;
  f.diag.backend = name();
  if (!extractor_) {
    f.reason = NoFixReason::kBackendError;
    f.detail = load_error_;
    return f;
  }
  try {
    return run_field_pipeline(request, map, o_.pipeline, *extractor_, name());
  } catch (const std::exception& e) {
    f.reason = NoFixReason::kBackendError;
    f.detail = std::string("inference failed: ") + e.what();
    return f;
  }
}

bool tensorrt_available() {
#ifdef ORTHONAV_HAVE_TENSORRT
  return true;
#else
  return false;
#endif
}

}  // namespace orthonav::vision
