#include "sim/sensor.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include <opencv2/imgproc.hpp>

#include "sim/random.hpp"

namespace orthonav::sim {

namespace {

// Standard-normal quantiles at the centres of 65536 equal-probability bins (Acklam's rational
// approximation refined by one Newton step on erfc): index with 16 uniform bits.
const std::vector<float>& normal_table() {
  static const std::vector<float> table = [] {
    std::vector<float> t(65536);
    for (size_t i = 0; i < t.size(); ++i) {
      const double p = (static_cast<double>(i) + 0.5) / static_cast<double>(t.size());
      const double q = std::min(p, 1.0 - p);
      // Acklam's approximation for the lower tail / central region.
      static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                                 1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00};
      static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                                 6.680131188771972e+01, -1.328068155288572e+01};
      static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                                 -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00};
      static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                                 3.754408661907416e+00};
      double x;
      if (q < 0.02425) {
        const double r = std::sqrt(-2.0 * std::log(q));
        x = (((((c[0] * r + c[1]) * r + c[2]) * r + c[3]) * r + c[4]) * r + c[5]) /
            ((((d[0] * r + d[1]) * r + d[2]) * r + d[3]) * r + 1.0);
      } else {
        const double r = q - 0.5, r2 = r * r;
        x = (((((a[0] * r2 + a[1]) * r2 + a[2]) * r2 + a[3]) * r2 + a[4]) * r2 + a[5]) * r /
            (((((b[0] * r2 + b[1]) * r2 + b[2]) * r2 + b[3]) * r2 + b[4]) * r2 + 1.0);
      }
      // One Newton step: Phi(x) = erfc(-x / sqrt 2) / 2.
      const double e = 0.5 * std::erfc(-x / std::sqrt(2.0)) - q;
      x -= e * std::sqrt(2.0 * std::numbers::pi) * std::exp(0.5 * x * x);
      t[i] = static_cast<float>(p < 0.5 ? x : -x);
    }
    return t;
  }();
  return table;
}

}  // namespace

SensorParams SensorParams::ideal() {
  SensorParams p;
  p.exposure_s = 0.0;
  p.optics_blur_sigma_px = 0.0;
  p.vignetting_at_corner = 0.0;
  p.shot_noise_electrons_per_dn = 0.0;
  p.read_noise_dn = 0.0;
  p.gain_drift_log_amplitude = 0.0;
  p.gain_step_rate_per_s = 0.0;
  p.gain_step_log_range = 0.0;
  p.white_balance_drift = 0.0;
  return p;
}

SensorModel::SensorModel(const SensorParams& params, cv::Size image_size, double duration_s, uint64_t seed)
    : params_(params), size_(image_size), seed_(seed) {
  Rng rng(derive_seed(seed, "sensor-schedule"));
  const double two_pi = 2.0 * std::numbers::pi;
  for (int i = 0; i < 3; ++i) {
    gain_waves_.push_back({params_.gain_drift_log_amplitude / std::sqrt(1.5), two_pi / rng.uniform(15.0, 90.0),
                           rng.uniform(0.0, two_pi)});
  }
  for (auto& waves : wb_waves_) {
    for (int i = 0; i < 2; ++i) {
      waves.push_back({params_.white_balance_drift / std::sqrt(1.0), two_pi / rng.uniform(20.0, 120.0),
                       rng.uniform(0.0, two_pi)});
    }
  }
  // Poisson-timed exposure steps over the flight.
  if (params_.gain_step_rate_per_s > 0.0) {
    double t = 0.0;
    while (true) {
      t += -std::log(std::max(1e-12, 1.0 - rng.uniform())) / params_.gain_step_rate_per_s;
      if (t > duration_s) break;
      gain_steps_.emplace_back(t, rng.uniform(-params_.gain_step_log_range, params_.gain_step_log_range));
    }
  }
  // Vignetting: 1 - v * rho^2 smoothed to a cos^4-like profile (rho = 1 at the corner).
  vignette_.create(size_, CV_32FC1);
  const double cx = 0.5 * (size_.width - 1), cy = 0.5 * (size_.height - 1);
  const double r_corner2 = cx * cx + cy * cy;
  for (int v = 0; v < size_.height; ++v) {
    float* row = vignette_.ptr<float>(v);
    for (int u = 0; u < size_.width; ++u) {
      const double rho2 = ((u - cx) * (u - cx) + (v - cy) * (v - cy)) / r_corner2;
      row[u] = static_cast<float>(1.0 - params_.vignetting_at_corner * rho2 * (1.0 - 0.3 * (1.0 - rho2)));
    }
  }
}

double SensorModel::log_gain(double t_s) const {
  double g = 0.0;
  for (const Wave& w : gain_waves_) g += w.amplitude * std::sin(w.omega_radps * t_s + w.phase_rad);
  // Steps replace the previous offset rather than accumulate, so the gain stays bounded.
  double offset = 0.0;
  for (const auto& [t_step, o] : gain_steps_) {
    if (t_step > t_s) break;
    offset = o;
  }
  return g + offset;
}

cv::Mat motion_blur_kernel(const Eigen::Vector2d& blur_px) {
  const double len = blur_px.norm();
  if (len < 0.2) return cv::Mat::ones(1, 1, CV_32F);
  const int half = static_cast<int>(std::ceil(0.5 * len)) + 1;
  cv::Mat k = cv::Mat::zeros(2 * half + 1, 2 * half + 1, CV_32F);
  // Splat evenly spaced samples of the segment bilinearly: sub-pixel lengths stay exact.
  const int n = std::max(16, static_cast<int>(std::ceil(len * 16)));
  for (int i = 0; i < n; ++i) {
    const double s = (i + 0.5) / n - 0.5;
    const double x = half + s * blur_px.x(), y = half + s * blur_px.y();
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    k.at<float>(y0, x0) += static_cast<float>((1 - fx) * (1 - fy));
    k.at<float>(y0, x0 + 1) += static_cast<float>(fx * (1 - fy));
    k.at<float>(y0 + 1, x0) += static_cast<float>((1 - fx) * fy);
    k.at<float>(y0 + 1, x0 + 1) += static_cast<float>(fx * fy);
  }
  return k / cv::sum(k)[0];
}

cv::Mat SensorModel::expose(const cv::Mat& radiance_bgr, double t_s, const Eigen::Vector2d& blur_px,
                            int frame_index) const {
  CV_Assert(radiance_bgr.type() == CV_32FC3 && radiance_bgr.size() == size_);
  cv::Mat img = radiance_bgr;
  const cv::Mat kernel = motion_blur_kernel(blur_px);
  if (kernel.total() > 1) {
    cv::Mat blurred;
    cv::filter2D(img, blurred, CV_32F, kernel, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
    img = blurred;
  }
  if (params_.optics_blur_sigma_px > 0.0) {
    cv::Mat blurred;
    cv::GaussianBlur(img, blurred, cv::Size(0, 0), params_.optics_blur_sigma_px, 0, cv::BORDER_REFLECT);
    img = blurred;
  }
  const double gain = std::exp(log_gain(t_s));
  float channel_gain[3];
  for (int c = 0; c < 3; ++c) {
    double wb = 0.0;
    for (const Wave& w : wb_waves_[c]) wb += w.amplitude * std::sin(w.omega_radps * t_s + w.phase_rad);
    channel_gain[c] = static_cast<float>(gain * (1.0 + wb));
  }
  // One pass: gain, vignetting, shot + read noise, quantisation. Noise samples come from a
  // stateless hash of (frame, pixel) through an inverse-normal table (16 bits per channel): as
  // deterministic as cv::RNG and much cheaper per sample. Sigma per signal level from a table too.
  const float inv_e = params_.shot_noise_electrons_per_dn > 0.0 ? static_cast<float>(1.0 / params_.shot_noise_electrons_per_dn) : 0.0f;
  const float read2 = static_cast<float>(params_.read_noise_dn * params_.read_noise_dn);
  const bool noisy = inv_e > 0.0f || read2 > 0.0f;
  const std::vector<float>& normal = normal_table();
  std::array<float, 512> sigma_of{};
  for (size_t i = 0; i < sigma_of.size(); ++i) sigma_of[i] = std::sqrt(static_cast<float>(i) * inv_e + read2);
  const uint64_t noise_seed = derive_seed(seed_, "pixel-noise", static_cast<uint64_t>(frame_index));
  cv::Mat out(size_, CV_8UC3);
  for (int v = 0; v < size_.height; ++v) {
    const float* in = img.ptr<float>(v);
    const float* vig = vignette_.ptr<float>(v);
    uint8_t* o = out.ptr<uint8_t>(v);
    for (int u = 0; u < size_.width; ++u) {
      const uint64_t h = noisy ? mix64(noise_seed + static_cast<uint64_t>(v) * size_.width + u) : 0;
      for (int c = 0; c < 3; ++c) {
        float x = in[3 * u + c] * vig[u] * channel_gain[c];
        if (noisy) {
          const int level = std::clamp(static_cast<int>(x), 0, static_cast<int>(sigma_of.size()) - 1);
          x += sigma_of[level] * normal[(h >> (16 * c)) & 0xFFFF];
        }
        o[3 * u + c] = cv::saturate_cast<uint8_t>(x);
      }
    }
  }
  return out;
}

cv::Mat SensorModel::cloud_radiance(int frame_index) const {
  cv::RNG rng(derive_seed(seed_, "cloud", static_cast<uint64_t>(frame_index)));
  // A few very low-frequency undulations plus faint fine structure: nothing a tracker can hold.
  cv::Mat coarse(4, 5, CV_32FC1), fine(size_.height / 16 + 2, size_.width / 16 + 2, CV_32FC1);
  rng.fill(coarse, cv::RNG::NORMAL, 0.0, 10.0);
  rng.fill(fine, cv::RNG::NORMAL, 0.0, 2.0);
  cv::Mat c_up, f_up;
  cv::resize(coarse, c_up, size_, 0, 0, cv::INTER_CUBIC);
  cv::resize(fine, f_up, size_, 0, 0, cv::INTER_CUBIC);
  cv::Mat luminance = c_up + f_up + 215.0;
  cv::Mat b = luminance + 6.0, g = luminance + 2.0, r = luminance.clone();
  cv::Mat out;
  cv::merge(std::vector<cv::Mat>{b, g, r}, out);
  return out;
}

}  // namespace orthonav::sim
