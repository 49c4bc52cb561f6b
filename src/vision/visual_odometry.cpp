#include "vision/visual_odometry.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <numbers>

#include "vision/camera_geometry.hpp"

namespace orthonav::vision {

struct VisualOdometry::State {
  bool have = false;
  double t_s = 0.0;
  geo::EulerRad attitude;
  double height_m = 0.0;
  double attitude_sigma_rad = 0.0;
  HeightBelow height_below;  // the terrain around the previous frame's nadir (empty: flat)
  cv::Size size;
  std::vector<cv::Mat> pyramid;
  std::vector<cv::Point2f> corners;  // processing pixels
  double scale = 1.0;                // processing / original
  bool have_motion = false;
  Eigen::Vector2d last_d_en = Eigen::Vector2d::Zero();
  double last_dt = 0.0;
  bool seen_frames = false;  // survives internal re-initialisation: later "first frames" are losses
  cv::Mat coarse;            // small float copy for the phase-correlation start (see coarse_shift)
  double coarse_scale = 1.0; // coarse / processing pixels
};

namespace {

// A small, windowed float copy of the processing image for phase correlation.
cv::Mat coarse_image(const cv::Mat& img, int max_width, double& scale) {
  scale = std::min(1.0, double(max_width) / img.cols);
  cv::Mat small, f;
  if (scale < 1.0) cv::resize(img, small, cv::Size(), scale, scale, cv::INTER_AREA);
  else small = img;
  small.convertTo(f, CV_32F);
  return f;
}

// Global image shift between two frames (processing pixels) by phase correlation: the LK start when
// no motion is known yet (after a loss, or frames far apart), so displacements beyond LK's capture
// range are still found. nullopt when the correlation has no clear peak.
std::optional<cv::Point2f> coarse_shift(const cv::Mat& prev, const cv::Mat& cur, double scale, double min_response) {
  if (prev.empty() || prev.size() != cur.size()) return std::nullopt;
  cv::Mat window;
  cv::createHanningWindow(window, cur.size(), CV_32F);
  double response = 0.0;
  const cv::Point2d d = cv::phaseCorrelate(prev, cur, window, &response);
  if (!(response >= min_response) || !std::isfinite(d.x) || !std::isfinite(d.y)) return std::nullopt;
  return cv::Point2f(float(d.x / scale), float(d.y / scale));
}

}  // namespace

const char* to_string(VoLoss loss) {
  switch (loss) {
    case VoLoss::kNone: return "none";
    case VoLoss::kFirstFrame: return "first_frame";
    case VoLoss::kBadInput: return "bad_input";
    case VoLoss::kNoTexture: return "no_texture";
    case VoLoss::kFewTracks: return "few_tracks";
    case VoLoss::kNoConsensus: return "no_consensus";
    case VoLoss::kInconsistent: return "inconsistent";
  }
  return "unknown";
}

VisualOdometry::VisualOdometry(const geo::CameraModel& camera, VoOptions options)
    : camera_(camera), o_(options), s_(std::make_shared<State>()) {}

void VisualOdometry::reset() { *s_ = State{}; }

namespace {

using Clock = std::chrono::steady_clock;

// Bucketed corner detection: strongest local maxima of the min-eigenvalue response per grid cell,
// above an absolute floor (so uniform ground yields few corners instead of amplified noise).
std::vector<cv::Point2f> detect_corners(const cv::Mat& img, const VoOptions& o, double& coverage) {
  cv::Mat resp;
  cv::cornerMinEigenVal(img, resp, 5, 3);
  double maxv = 0;
  cv::minMaxLoc(resp, nullptr, &maxv);
  const float thr = float(std::max(o.min_corner_response, o.corner_quality * maxv));
  cv::Mat dil;
  cv::dilate(resp, dil, cv::Mat::ones(5, 5, CV_8U));
  const int gc = std::max(1, o.grid_cols), gr = std::max(1, o.grid_rows);
  std::vector<std::vector<std::pair<float, cv::Point2f>>> cells(size_t(gc * gr));
  const int margin = o.lk_window_px / 2 + 2;
  for (int y = margin; y < img.rows - margin; ++y) {
    const float* r = resp.ptr<float>(y);
    const float* d = dil.ptr<float>(y);
    const int cy = std::min(gr - 1, y * gr / img.rows);
    for (int x = margin; x < img.cols - margin; ++x) {
      if (r[x] < thr || r[x] < d[x]) continue;
      const int cx = std::min(gc - 1, x * gc / img.cols);
      cells[size_t(cy * gc + cx)].push_back({r[x], cv::Point2f(float(x), float(y))});
    }
  }
  std::vector<cv::Point2f> out;
  int filled = 0;
  for (auto& c : cells) {
    if (c.empty()) continue;
    ++filled;
    const size_t k = std::min(c.size(), size_t(std::max(1, o.per_cell)));
    std::partial_sort(c.begin(), c.begin() + long(k), c.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
    for (size_t i = 0; i < k; ++i) out.push_back(c[i].second);
  }
  coverage = double(filled) / (gc * gr);
  return out;
}

// ORB matches between two processing images (Lowe's ratio test, one match per current feature):
// point pairs (previous, current) in processing pixels, found without any motion prior.
void match_features(const cv::Mat& prev, const cv::Mat& cur, const VoOptions& o, std::vector<cv::Point2f>& p0,
                    std::vector<cv::Point2f>& p1) {
  p0.clear(), p1.clear();
  const cv::Ptr<cv::ORB> orb = cv::ORB::create(o.reacquire_features);
  std::vector<cv::KeyPoint> k0, k1;
  cv::Mat d0, d1;
  orb->detectAndCompute(prev, cv::noArray(), k0, d0);
  orb->detectAndCompute(cur, cv::noArray(), k1, d1);
  if (d0.rows < 2 || d1.rows < 2) return;
  cv::BFMatcher bf(cv::NORM_HAMMING);
  std::vector<std::vector<cv::DMatch>> knn;
  bf.knnMatch(d1, d0, knn, 2);
  for (const auto& m : knn) {
    if (m.size() < 2 || m[0].distance >= o.reacquire_ratio * m[1].distance) continue;
    p0.push_back(k0[size_t(m[0].trainIdx)].pt);
    p1.push_back(k1[size_t(m[0].queryIdx)].pt);
  }
}

// What the ground fit needs besides the point pairs.
struct FitContext {
  double gsd_proc_m = 0.0;       // ground size of a processing pixel at nadir
  double height_mean_m = 0.0;    // of the two frames
  double heading_sigma_rad = 0.0;
  double tilt_var_m2 = 0.0;      // ground shift variance of both frames from their roll/pitch errors
};

// The aircraft displacement from point pairs on the ground (a: current frame, b: previous frame,
// east/north metres from each frame's nadir point): a robust similarity b = s R a + t; t is where
// the current nadir lies in the previous frame's ground coordinates. Its covariance adds what the
// images cannot reveal: attitude noise (x height), heading error (across the motion), height error
// (along it). False with r.reason / r.loss set when no consistent motion explains the pairs.
bool fit_ground_motion(const std::vector<cv::Point2f>& a, const std::vector<cv::Point2f>& b, const FitContext& c,
                       const VoOptions& o, VoResult& r, Eigen::Vector2d& t_en) {
  r.tracked = int(a.size());
  if (r.tracked < o.min_inliers) {
    r.reason = "too few tracked corners (" + std::to_string(r.tracked) + ")";
    r.loss = VoLoss::kFewTracks;
    return false;
  }
  std::vector<unsigned char> inl;
  const cv::Mat m = cv::estimateAffinePartial2D(a, b, inl, cv::RANSAC, o.ransac_px * c.gsd_proc_m, 2000, 0.995, 10);
  int n = 0;
  for (auto v : inl) n += v;
  r.inliers = n;
  if (m.empty() || n < o.min_inliers || n < o.min_inlier_ratio * r.tracked) {
    r.reason = "no consistent ground motion (" + std::to_string(n) + " of " + std::to_string(r.tracked) + " agree)";
    r.loss = VoLoss::kNoConsensus;
    return false;
  }
  Eigen::Matrix2d lin;
  lin << m.at<double>(0, 0), m.at<double>(0, 1), m.at<double>(1, 0), m.at<double>(1, 1);
  t_en = {m.at<double>(0, 2), m.at<double>(1, 2)};
  r.rotation_residual_deg = std::atan2(lin(1, 0), lin(0, 0)) * 180.0 / std::numbers::pi;
  r.scale_residual = std::sqrt(std::abs(lin.determinant()));
  double res2 = 0, spread2 = 0;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < a.size(); ++i)
    if (inl[i]) centroid += Eigen::Vector2d(a[i].x, a[i].y);
  centroid /= n;
  for (size_t i = 0; i < a.size(); ++i) {
    if (!inl[i]) continue;
    const Eigen::Vector2d ai(a[i].x, a[i].y), bi(b[i].x, b[i].y);
    res2 += (lin * ai + t_en - bi).squaredNorm();
    spread2 += (ai - centroid).squaredNorm();
  }
  r.residual_rms_m = std::sqrt(res2 / n);
  if (std::abs(r.rotation_residual_deg) > o.max_rotation_deg || std::abs(r.scale_residual - 1) > o.max_scale_dev) {
    r.reason = "ground motion inconsistent with the attitude/height (rotation " +
               std::to_string(r.rotation_residual_deg) + " deg, scale " + std::to_string(r.scale_residual) + ")";
    r.loss = VoLoss::kInconsistent;
    return false;
  }
  const double sigma2 = res2 / std::max(1, 2 * n - 4);
  const double lever = spread2 > 0 ? centroid.squaredNorm() / (spread2 / n) : 1.0;
  const double var_fit = o.cov_inflation * sigma2 * (1.0 + lever) / n;
  Eigen::Matrix2d cov_en = Eigen::Matrix2d::Identity() * (var_fit + c.tilt_var_m2 + std::pow(0.2 * c.gsd_proc_m, 2));
  cov_en += std::pow(o.height_sigma_rel, 2) * t_en * t_en.transpose();
  const Eigen::Vector2d across(-t_en.y(), t_en.x());
  cov_en += c.heading_sigma_rad * c.heading_sigma_rad * across * across.transpose();
  r.displacement_ne_m = {t_en.y(), t_en.x()};
  r.cov_ne_m2 << cov_en(1, 1), cov_en(1, 0), cov_en(0, 1), cov_en(0, 0);
  r.loss = VoLoss::kNone;
  r.reason.clear();
  r.valid = true;
  return true;
}

}  // namespace

VoResult VisualOdometry::process(const VoFrame& frame) {
  const auto t_start = Clock::now();
  auto frame_attitude_sigma = [this](const VoFrame& f) {
    return f.attitude_sigma_rad >= 0 ? f.attitude_sigma_rad : o_.attitude_noise_rad;
  };
  VoResult r;
  r.t1_s = frame.t_s;
  r.t0_s = s_->have ? s_->t_s : frame.t_s;
  auto finish = [&](VoResult& x) -> VoResult {
    x.ms = std::chrono::duration<double, std::milli>(Clock::now() - t_start).count();
    return x;
  };
  auto lose = [&](const std::string& why, bool keep_frame) -> VoResult {
    r.valid = false;
    r.tracking_lost = true;
    r.reason = why;
    r.loss = VoLoss::kBadInput;
    if (!keep_frame) {
      *s_ = State{};
      s_->seen_frames = true;
    }
    return finish(r);
  };
  try {
    cv::Mat grey = to_grey8(frame.image);
    if (grey.empty()) return lose("unusable image", false);
    // Intrinsics follow the image if it arrives resized (same aspect).
    geo::CameraModel cam = camera_;
    if (grey.cols != cam.width_px || grey.rows != cam.height_px) {
      const double sx = double(grey.cols) / std::max(1, cam.width_px), sy = double(grey.rows) / std::max(1, cam.height_px);
      if (std::abs(sx - sy) > 0.02 * sx) return lose("image size does not match the camera model", false);
      cam.fx_px *= sx, cam.fy_px *= sy, cam.cx_px = (cam.cx_px + 0.5) * sx - 0.5, cam.cy_px = (cam.cy_px + 0.5) * sy - 0.5;
      cam.width_px = grey.cols, cam.height_px = grey.rows;
    }
    const GroundProjector proj(cam, frame.attitude, frame.height_agl_m, frame.height_below);
    if (!proj.valid()) return lose("camera, attitude or height unusable", false);
    if (s_->have && !(frame.t_s > s_->t_s)) return lose("frame time not after the previous frame", false);

    const double scale = std::min(1.0, double(o_.max_width_px) / grey.cols);
    cv::Mat img;
    if (scale < 1.0) cv::resize(grey, img, cv::Size(), scale, scale, cv::INTER_AREA);
    else img = grey;
    std::vector<cv::Mat> pyr;
    const cv::Size win(o_.lk_window_px, o_.lk_window_px);
    cv::buildOpticalFlowPyramid(img, pyr, win, o_.lk_levels, true);
    auto to_orig = [&](const cv::Point2f& p) { return cv::Point2f(float((p.x + 0.5) / scale - 0.5), float((p.y + 0.5) / scale - 0.5)); };
    auto to_proc = [&](const cv::Point2d& p) { return cv::Point2f(float((p.x + 0.5) * scale - 0.5), float((p.y + 0.5) * scale - 0.5)); };

    bool motion_ok = false;
    if (s_->have && s_->size == img.size() && !s_->corners.empty()) {
      const double dt = frame.t_s - s_->t_s;
      const GroundProjector prev(cam, s_->attitude, s_->height_m, s_->height_below);
      // Pixel pairs (previous, current; processing pixels) -> ground pairs (current, previous).
      auto to_ground = [&](const std::vector<cv::Point2f>& q0, const std::vector<cv::Point2f>& q1,
                           std::vector<cv::Point2f>& a, std::vector<cv::Point2f>& b) {
        std::vector<cv::Point2f> q0o(q0.size()), q1o(q1.size());
        for (size_t i = 0; i < q0.size(); ++i) q0o[i] = to_orig(q0[i]), q1o[i] = to_orig(q1[i]);
        std::vector<Eigen::Vector2d> g0, g1;
        std::vector<unsigned char> ok0, ok1;
        prev.pixels_to_ground_en_m(q0o, g0, ok0);
        proj.pixels_to_ground_en_m(q1o, g1, ok1);
        a.clear(), b.clear();
        for (size_t i = 0; i < q0.size(); ++i) {
          if (!ok0[i] || !ok1[i]) continue;
          a.emplace_back(float(g1[i].x()), float(g1[i].y()));
          b.emplace_back(float(g0[i].x()), float(g0[i].y()));
        }
      };
      const std::vector<cv::Point2f>& p0 = s_->corners;
      std::vector<cv::Point2f> p0o(p0.size());
      for (size_t i = 0; i < p0.size(); ++i) p0o[i] = to_orig(p0[i]);
      std::vector<Eigen::Vector2d> g1;
      std::vector<unsigned char> ok1;
      prev.pixels_to_ground_en_m(p0o, g1, ok1);
      // Initial flow from the attitude change and the last motion: large turns and 3 fps motion
      // then fall inside LK's capture range.
      const Eigen::Vector2d d_pred =
          s_->have_motion && s_->last_dt > 0 ? Eigen::Vector2d(s_->last_d_en * std::min(3.0, dt / s_->last_dt)) : Eigen::Vector2d::Zero();
      std::vector<cv::Point2f> p1(p0.size());
      for (size_t i = 0; i < p0.size(); ++i) {
        p1[i] = p0[i];
        if (!ok1[i]) continue;
        if (const auto q = proj.ground_en_to_pixel(g1[i] - d_pred)) p1[i] = to_proc(*q);
      }
      if (!s_->have_motion && o_.coarse_width_px > 0) {
        double cs = 1.0;
        const cv::Mat cur = coarse_image(img, o_.coarse_width_px, cs);
        if (const auto shift = coarse_shift(s_->coarse, cur, cs, o_.coarse_min_response))
          for (size_t i = 0; i < p0.size(); ++i) p1[i] = p0[i] + *shift;
      }
      std::vector<unsigned char> st, st_back;
      std::vector<float> err;
      const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
      cv::calcOpticalFlowPyrLK(s_->pyramid, pyr, p0, p1, st, err, win, o_.lk_levels, crit, cv::OPTFLOW_USE_INITIAL_FLOW);
      std::vector<cv::Point2f> pb = p0;
      cv::calcOpticalFlowPyrLK(pyr, s_->pyramid, p1, pb, st_back, err, win, o_.lk_levels, crit, cv::OPTFLOW_USE_INITIAL_FLOW);
      std::vector<cv::Point2f> k0, k1;  // tracks that survived (processing pixels)
      for (size_t i = 0; i < p0.size(); ++i) {
        if (!st[i] || !st_back[i] || !ok1[i]) continue;
        if (cv::norm(pb[i] - p0[i]) > o_.fb_max_px) continue;
        if (p1[i].x < 0 || p1[i].y < 0 || p1[i].x > float(img.cols - 1) || p1[i].y > float(img.rows - 1)) continue;
        k0.push_back(p0[i]);
        k1.push_back(p1[i]);
      }
      std::vector<cv::Point2f> a, b;  // current ground -> previous ground (east, north metres)
      to_ground(k0, k1, a, b);
      FitContext fc;
      fc.gsd_proc_m = proj.nadir_gsd_m() / scale;
      fc.height_mean_m = 0.5 * (frame.height_agl_m + s_->height_m);
      fc.heading_sigma_rad = frame.heading_sigma_rad >= 0 ? frame.heading_sigma_rad : o_.heading_sigma_rad;
      const double att1 = frame_attitude_sigma(frame) * frame.height_agl_m, att0 = s_->attitude_sigma_rad * s_->height_m;
      fc.tilt_var_m2 = att1 * att1 + att0 * att0;
      Eigen::Vector2d t_en;
      motion_ok = fit_ground_motion(a, b, fc, o_, r, t_en);
      if (!motion_ok && o_.reacquire_features > 0) {
        // LK lost the pair: match features instead (no motion prior needed), same fit and gates.
        VoResult alt = r;
        match_features(s_->pyramid.front(), img, o_, k0, k1);
        to_ground(k0, k1, a, b);
        if (fit_ground_motion(a, b, fc, o_, alt, t_en)) {
          alt.reacquired = true;
          r = alt;
          motion_ok = true;
        } else {
          r.reason += "; re-acquisition: " + alt.reason;
        }
      }
      if (motion_ok) {
        s_->last_d_en = t_en;
        s_->last_dt = dt;
      }
      r.tracking_lost = !r.valid;
    } else if (!s_->have) {
      r.reason = s_->seen_frames ? "re-initialising after a bad frame" : "first frame";
      r.loss = s_->seen_frames ? VoLoss::kBadInput : VoLoss::kFirstFrame;
      r.tracking_lost = s_->seen_frames;
    } else {
      r.tracking_lost = true;
      r.reason = s_->corners.empty() ? "previous frame had no usable corners" : "frame size changed";
      r.loss = s_->corners.empty() ? VoLoss::kNoTexture : VoLoss::kBadInput;
    }
    s_->have_motion = motion_ok;

    // Corners of this frame, to be tracked into the next one.
    double coverage = 0;
    s_->corners = detect_corners(img, o_, coverage);
    r.corners = int(s_->corners.size());
    r.cell_coverage = coverage;
    r.keypoint_density = 1e4 * r.corners / double(img.total());
    s_->pyramid = std::move(pyr);
    if (o_.coarse_width_px > 0) s_->coarse = coarse_image(img, o_.coarse_width_px, s_->coarse_scale);
    s_->size = img.size();
    s_->scale = scale;
    s_->attitude = frame.attitude;
    s_->height_m = frame.height_agl_m;
    s_->attitude_sigma_rad = frame_attitude_sigma(frame);
    s_->height_below = frame.height_below;
    s_->t_s = frame.t_s;
    s_->have = true;
    s_->seen_frames = true;
    return finish(r);
  } catch (const std::exception& e) {
    return lose(std::string("internal error: ") + e.what(), false);
  }
}

}  // namespace orthonav::vision
