#include "vision/structure.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>

namespace orthonav::vision {

cv::Mat orientation_field(const cv::Mat& grey8, const cv::Mat& valid, const StructureOptions& o, double* mean_weight,
                          cv::Mat* valid_out) {
  if (mean_weight) *mean_weight = 0.0;
  if (grey8.empty() || grey8.type() != CV_8UC1) return {};
  cv::Mat f;
  grey8.convertTo(f, CV_32F, 1.0 / 255.0);
  if (o.blur_sigma_px > 0.05) cv::GaussianBlur(f, f, cv::Size(), o.blur_sigma_px);
  cv::Mat gx, gy;
  cv::Sobel(f, gx, CV_32F, 1, 0, 3, 0.125);
  cv::Sobel(f, gy, CV_32F, 0, 1, 3, 0.125);
  cv::Mat m2 = gx.mul(gx) + gy.mul(gy);
  cv::Mat m;
  cv::sqrt(m2, m);

  cv::Mat v;
  if (valid.empty()) {
    v = cv::Mat(grey8.size(), CV_8UC1, cv::Scalar(255));
  } else {
    v = valid > 0;
  }
  if (o.border_erode_px > 0) {
    // Border pixels carry the artificial edge between image and no-data (and blur reaches it).
    const int k = 2 * (o.border_erode_px + int(std::ceil(o.blur_sigma_px))) + 1;
    cv::erode(v, v, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)), cv::Point(-1, -1), 1,
              cv::BORDER_CONSTANT, cv::Scalar(0));
  }
  const double valid_px = cv::countNonZero(v);
  if (valid_px < 16) return {};
  const double mean_m = cv::mean(m, v)[0];
  cv::Mat eps2;
  const double eps_global = std::max(1e-4, o.eps_rel * mean_m);
  if (o.local_norm_px > 2) {
    // Local knee with a global floor: flat water stays flat instead of being amplified.
    cv::Mat mm;
    m.copyTo(mm);
    mm.setTo(0, ~v);
    cv::Mat vf;
    v.convertTo(vf, CV_32F, 1.0 / 255.0);
    cv::Mat local, cnt;
    cv::boxFilter(mm, local, CV_32F, cv::Size(o.local_norm_px, o.local_norm_px));
    cv::boxFilter(vf, cnt, CV_32F, cv::Size(o.local_norm_px, o.local_norm_px));
    local = local / (cnt + 1e-6f);
    cv::Mat e = cv::max(local * o.eps_rel, 0.3 * eps_global);
    eps2 = e.mul(e);
  } else {
    eps2 = cv::Mat(m.size(), CV_32F, cv::Scalar(eps_global * eps_global));
  }
  cv::Mat w = m2 / (m2 + eps2);
  cv::Mat inv = w / (m2 + 1e-12f);
  std::vector<cv::Mat> ch(2);
  ch[0] = (gx.mul(gx) - gy.mul(gy)).mul(inv);
  ch[1] = (2 * gx.mul(gy)).mul(inv);
  ch[0].setTo(0, ~v);
  ch[1].setTo(0, ~v);
  if (mean_weight) *mean_weight = cv::mean(w, v)[0];
  if (valid_out) *valid_out = v;
  cv::Mat out;
  cv::merge(ch, out);
  return out;
}

namespace {
// Sum over channels of the plain cross-correlation; matchTemplate takes at most 4 channels at once.
cv::Mat multi_channel_ccorr(const cv::Mat& search, const cv::Mat& templ) {
  cv::Mat acc;
  const int cn = search.channels();
  if (cn <= 4) {
    cv::matchTemplate(search, templ, acc, cv::TM_CCORR);
    return acc;
  }
  std::vector<cv::Mat> sp, tp;
  cv::split(search, sp);
  cv::split(templ, tp);
  for (int c0 = 0; c0 < cn; c0 += 4) {
    const int n = std::min(4, cn - c0);
    cv::Mat s4, t4, r;
    cv::merge(std::vector<cv::Mat>(sp.begin() + c0, sp.begin() + c0 + n), s4);
    cv::merge(std::vector<cv::Mat>(tp.begin() + c0, tp.begin() + c0 + n), t4);
    cv::matchTemplate(s4, t4, r, cv::TM_CCORR);
    if (acc.empty()) acc = r; else acc += r;
  }
  return acc;
}

cv::Mat channel_energy(const cv::Mat& field) {
  cv::Mat sq = field.mul(field);
  cv::Mat flat = sq.reshape(1, int(sq.total()));
  cv::Mat e;
  cv::reduce(flat, e, 1, cv::REDUCE_SUM, CV_32F);
  return e.reshape(1, field.rows);
}
}  // namespace

void masked_field_correlation(const cv::Mat& search_field, const cv::Mat& search_valid, const cv::Mat& templ_field,
                              const cv::Mat& templ_valid, cv::Mat& score, cv::Mat& overlap) {
  score.release();
  overlap.release();
  if (search_field.empty() || templ_field.empty() || search_field.cols < templ_field.cols ||
      search_field.rows < templ_field.rows || search_field.type() != templ_field.type() ||
      search_field.depth() != CV_32F || search_valid.size() != search_field.size() ||
      templ_valid.size() != templ_field.size())
    return;
  cv::Mat num = multi_channel_ccorr(search_field, templ_field);
  cv::Mat energy = channel_energy(search_field);
  cv::Mat tmask, smask;
  templ_valid.convertTo(tmask, CV_32F, 1.0 / 255.0);
  search_valid.convertTo(smask, CV_32F, 1.0 / 255.0);
  cv::Mat den, cnt;
  cv::matchTemplate(energy, tmask, den, cv::TM_CCORR);
  cv::matchTemplate(smask, tmask, cnt, cv::TM_CCORR);
  const double tnorm = cv::sum(channel_energy(templ_field))[0];
  const double tcount = std::max(1.0, cv::sum(tmask)[0]);
  overlap = cnt / tcount;
  // DFT round-off leaves tiny negative energies where the search image is empty.
  cv::Mat d = cv::max(den, 1e-6 * tnorm + 1e-9) * tnorm;
  cv::sqrt(d, d);
  score = num / d;
}

bool find_peak(const cv::Mat& score_in, const cv::Mat& overlap, double min_overlap, int exclusion_px, PeakInfo& peak) {
  peak = PeakInfo{};
  if (score_in.empty() || overlap.size() != score_in.size()) return false;
  cv::Mat ok = overlap >= min_overlap;
  if (cv::countNonZero(ok) == 0) return false;
  cv::Mat s = score_in.clone();
  s.setTo(-2.0, ~ok);
  double best = 0;
  cv::Point loc;
  cv::minMaxLoc(s, nullptr, &best, nullptr, &loc);
  if (best < -1.5) return false;
  peak.score = best;
  // Parabolic subpixel refinement where both neighbours are usable.
  auto sub = [&](float a, float b, float c) {
    const double denom = a - 2 * b + c;
    return (a > -1.5f && c > -1.5f && denom < 0) ? std::clamp(0.5 * (a - c) / denom, -0.5, 0.5) : 0.0;
  };
  double dx = 0, dy = 0;
  if (loc.x > 0 && loc.x < s.cols - 1)
    dx = sub(s.at<float>(loc.y, loc.x - 1), s.at<float>(loc.y, loc.x), s.at<float>(loc.y, loc.x + 1));
  if (loc.y > 0 && loc.y < s.rows - 1)
    dy = sub(s.at<float>(loc.y - 1, loc.x), s.at<float>(loc.y, loc.x), s.at<float>(loc.y + 1, loc.x));
  peak.location = {loc.x + dx, loc.y + dy};
  cv::Mat rest = ok.clone();
  cv::circle(rest, loc, std::max(1, exclusion_px), cv::Scalar(0), cv::FILLED);
  if (cv::countNonZero(rest) < 4) {
    peak.second_score = -1.0;
    peak.mean = 0.0;
    peak.stddev = 0.0;
    return true;
  }
  cv::Mat s2 = s.clone();
  s2.setTo(-2.0, ~rest);
  double second = 0;
  cv::minMaxLoc(s2, nullptr, &second);
  peak.second_score = second;
  cv::Scalar mean, sd;
  cv::meanStdDev(score_in, mean, sd, rest);
  peak.mean = mean[0];
  peak.stddev = sd[0];
  return true;
}

}  // namespace orthonav::vision
