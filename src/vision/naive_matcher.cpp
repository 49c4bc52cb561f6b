// The naive baseline (see cpu_matcher.hpp): kept deliberately simple; it is the yardstick.
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>

#include "vision/camera_geometry.hpp"
#include "vision/cpu_matcher.hpp"

namespace orthonav::vision {

SatelliteFix NaiveSiftMatcher::match(const MatchRequest& req, const maps::MapSource& map) {
  const auto t0 = std::chrono::steady_clock::now();
  SatelliteFix fix;
  fix.t_frame_s = req.t_frame_s;
  fix.diag.backend = name();
  auto done = [&](NoFixReason r, const std::string& d) {
    fix.ok = r == NoFixReason::kNone;
    fix.reason = r;
    fix.detail = d;
    fix.diag.ms_total = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return fix;
  };
  try {
    std::string why;
    geo::CameraModel cam;
    if (!prepare_request(req, cam, why)) return done(NoFixReason::kBadInput, why);
    const GroundProjector proj(cam, req.attitude, req.height_agl_m);
    const cv::Mat grey = to_grey8(req.image);
    if (!proj.valid() || grey.empty()) return done(NoFixReason::kBadInput, "unusable frame");
    const auto fp = proj.footprint_en_m(4);
    double extent = 0;
    for (const auto& p : fp) extent = std::max(extent, p.norm());
    const double radius = search_radius_m(req, 30.0);
    const double gsd = std::max(map.native_gsd_m(), 2 * (extent + radius) / max_window_px);
    const int side = int(std::ceil(2 * (extent + radius) / gsd));
    fix.diag.search_radius_m = radius;
    fix.diag.coarse_gsd_m = fix.diag.fine_gsd_m = gsd;
    const maps::MapWindow w = map.window({req.predicted, gsd, 0.0, side, side});
    if (w.valid_fraction < 0.05) return done(NoFixReason::kNoMapCoverage, "no imagery");
    auto sift = cv::SIFT::create(max_features);
    std::vector<cv::KeyPoint> kq, km;
    cv::Mat dq, dm;
    sift->detectAndCompute(grey, cv::noArray(), kq, dq);
    sift->detectAndCompute(to_grey8(w.image), w.valid, km, dm);
    if (kq.size() < 4 || km.size() < 4) return done(NoFixReason::kLowStructure, "too few keypoints");
    cv::BFMatcher bf(cv::NORM_L2);
    std::vector<std::vector<cv::DMatch>> knn;
    bf.knnMatch(dq, dm, knn, 2);
    std::vector<cv::Point2f> a, b;
    for (const auto& m : knn)
      if (m.size() == 2 && m[0].distance < ratio * m[1].distance) {
        a.push_back(kq[size_t(m[0].queryIdx)].pt);
        b.push_back(km[size_t(m[0].trainIdx)].pt);
      }
    if (a.size() < 4) return done(NoFixReason::kWeakPeak, "too few ratio-test matches");
    std::vector<unsigned char> inl;
    const cv::Mat h = cv::findHomography(a, b, cv::RANSAC, ransac_px, inl);
    int n = 0;
    for (auto v : inl) n += v;
    fix.diag.patches_tried = int(a.size());
    fix.diag.patches_inliers = n;
    if (h.empty() || n < min_inliers) return done(NoFixReason::kGeometryRejected, "too few homography inliers");
    // Frame centre through H, then back to the nadir point with the attitude.
    std::vector<cv::Point2f> c{{float(cam.cx_px), float(cam.cy_px)}}, cm;
    cv::perspectiveTransform(c, cm, h);
    const auto centre_en = proj.pixel_to_ground_en_m(cv::Point2d(cam.cx_px, cam.cy_px));
    const Eigen::Vector2d en = w.pixel_to_en_m(cm[0].x, cm[0].y) - (centre_en ? *centre_en : Eigen::Vector2d::Zero());
    fix.position = w.pixel_to_latlon(w.en_m_to_pixel(en).x(), w.en_m_to_pixel(en).y());
    fix.cov_ne_m2 = Eigen::Matrix2d::Identity() * 100.0;  // what a newcomer hard-codes
    fix.diag.offset_from_prior_m = geo::horizontal_error_m(req.predicted, fix.position);
    return done(NoFixReason::kNone, std::to_string(n) + " inliers");
  } catch (const std::exception& e) {
    return done(NoFixReason::kBackendError, e.what());
  }
}

}  // namespace orthonav::vision
