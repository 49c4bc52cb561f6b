#include "vision/cpu_matcher.hpp"

#include <Eigen/Eigenvalues>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>

#include "vision/camera_geometry.hpp"
#include "vision/field_pipeline.hpp"

namespace orthonav::vision {

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

SatelliteFix& reject(SatelliteFix& f, NoFixReason r, const std::string& detail) {
  f.ok = false;
  f.reason = r;
  f.detail = detail;
  return f;
}

std::string fmt(double v, int prec = 2) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", prec, v);
  return b;
}

// A feature field cropped to the bounding box of its valid pixels.
struct Cropped {
  cv::Mat data, valid;
  cv::Point offset;  // crop origin in the uncropped image
  double mean_weight = 0;
};

bool crop_to_valid(const FeatureField& f, Cropped& c) {
  if (f.data.empty() || f.valid.empty()) return false;
  const cv::Rect box = cv::boundingRect(f.valid);
  if (box.width < 8 || box.height < 8) return false;
  c.data = f.data(box);
  c.valid = f.valid(box);
  c.offset = box.tl();
  c.mean_weight = f.mean_weight;
  return true;
}

// Mean per-pixel feature norm over the valid part of a patch (structure strength).
double patch_strength(const cv::Mat& data, const cv::Mat& valid) {
  cv::Mat sq = data.mul(data);
  cv::Mat e;
  cv::reduce(sq.reshape(1, int(sq.total())), e, 1, cv::REDUCE_SUM, CV_32F);
  cv::sqrt(e, e);
  return cv::mean(e.reshape(1, data.rows), valid)[0];
}

}  // namespace

const char* to_string(NoFixReason r) {
  switch (r) {
    case NoFixReason::kNone: return "fix";
    case NoFixReason::kBadInput: return "bad_input";
    case NoFixReason::kNoMapCoverage: return "no_map_coverage";
    case NoFixReason::kLowStructure: return "low_structure";
    case NoFixReason::kWeakPeak: return "weak_peak";
    case NoFixReason::kAmbiguous: return "ambiguous";
    case NoFixReason::kGeometryRejected: return "geometry_rejected";
    case NoFixReason::kBackendError: return "backend_error";
  }
  return "unknown";
}

double search_radius_m(const MatchRequest& request, double margin_m) {
  if (request.search_radius_override_m > 0 && std::isfinite(request.search_radius_override_m))
    return request.search_radius_override_m;
  const Eigen::Matrix2d c = 0.5 * (request.predicted_cov_ne_m2 + request.predicted_cov_ne_m2.transpose());
  if (!c.allFinite()) return margin_m;
  const double lmax = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(c, Eigen::EigenvaluesOnly).eigenvalues().maxCoeff();
  return 3.0 * std::sqrt(std::max(0.0, lmax)) + margin_m;
}

bool prepare_request(const MatchRequest& r, geo::CameraModel& cam, std::string& why) {
  cam = r.camera;
  if (r.image.empty() || r.image.rows < 16 || r.image.cols < 16) return why = "empty or tiny image", false;
  if (cam.width_px <= 0 || cam.height_px <= 0 || !(cam.fx_px > 0) || !(cam.fy_px > 0))
    return why = "camera model has no intrinsics", false;
  if (!geo::is_valid(r.predicted)) return why = "predicted position is not a valid lat/lon", false;
  if (!r.predicted_cov_ne_m2.allFinite() || r.predicted_cov_ne_m2(0, 0) < 0 || r.predicted_cov_ne_m2(1, 1) < 0)
    return why = "predicted covariance is not finite/positive", false;
  if (!std::isfinite(r.height_agl_m) || r.height_agl_m < 5.0) return why = "height above ground unusable", false;
  if (r.image.cols != cam.width_px || r.image.rows != cam.height_px) {
    // A resized frame keeps its geometry if the aspect ratio matches: scale the intrinsics.
    const double sx = double(r.image.cols) / cam.width_px, sy = double(r.image.rows) / cam.height_px;
    if (std::abs(sx - sy) > 0.02 * sx) return why = "image size does not match the camera model", false;
    cam.fx_px *= sx, cam.fy_px *= sy;
    cam.cx_px = (cam.cx_px + 0.5) * sx - 0.5, cam.cy_px = (cam.cy_px + 0.5) * sy - 0.5;
    cam.width_px = r.image.cols, cam.height_px = r.image.rows;
  }
  return true;
}

bool StructureFieldExtractor::extract(const cv::Mat& grey8, const cv::Mat& valid, double /*gsd_m*/, FeatureField& out,
                                      std::string& error) const {
  out = FeatureField{};
  out.data = orientation_field(grey8, valid, o_, &out.mean_weight, &out.valid);
  if (out.data.empty()) return error = "no valid pixels", false;
  return true;
}

SatelliteFix run_field_pipeline(const MatchRequest& req, const maps::MapSource& map, const CpuMatcherOptions& o,
                                const FieldExtractor& extractor, const std::string& backend_name) {
  const auto t_start = Clock::now();
  SatelliteFix fix;
  fix.t_frame_s = req.t_frame_s;
  fix.diag.backend = backend_name;
  auto finish = [&](SatelliteFix& f) -> SatelliteFix {
    f.diag.ms_total = ms_since(t_start);
    return f;
  };
  std::string why;
  geo::CameraModel cam;
  if (!prepare_request(req, cam, why)) return finish(reject(fix, NoFixReason::kBadInput, why));
  const cv::Mat grey = to_grey8(req.image);
  if (grey.empty()) return finish(reject(fix, NoFixReason::kBadInput, "image format not usable"));
  fix.diag.frame_px = std::int64_t(grey.total());
  const GroundProjector proj0(cam, req.attitude, req.height_agl_m, req.height_below);
  if (!proj0.valid()) return finish(reject(fix, NoFixReason::kBadInput, "camera/attitude/height not usable"));
  const auto fp = proj0.footprint_en_m(8);
  if (fp.size() < 8) return finish(reject(fix, NoFixReason::kBadInput, "the camera does not see the ground"));
  Eigen::Vector2d lo(1e18, 1e18), hi(-1e18, -1e18);
  for (const auto& p : fp) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double long_m = (hi - lo).maxCoeff();
  // The footprint's own short side (ground length across the image), whatever the heading.
  double short_m = std::max(1.0, (hi - lo).minCoeff());
  {
    const double w = cam.width_px - 1.0, h = cam.height_px - 1.0;
    const auto l = proj0.pixel_to_ground_en_m({0, h / 2}), r = proj0.pixel_to_ground_en_m({w, h / 2});
    const auto u = proj0.pixel_to_ground_en_m({w / 2, 0}), d = proj0.pixel_to_ground_en_m({w / 2, h});
    if (l && r && u && d) short_m = std::max(1.0, std::min((*r - *l).norm(), (*d - *u).norm()));
  }
  const double diag_m = (hi - lo).norm();
  const double radius = std::min(search_radius_m(req, o.margin_m), o.max_search_radius_m);
  const double native = std::max(0.01, map.native_gsd_m());
  const double gsd_c = std::max({native, proj0.nadir_gsd_m(), long_m / o.coarse_template_px,
                                 (long_m + 2 * radius) / o.max_search_px});
  double gsd_f = std::max({native, proj0.nadir_gsd_m(), gsd_c / std::max(1.0, o.fine_ratio)});
  if (gsd_f > 0.9 * gsd_c) gsd_f = gsd_c;
  fix.diag.search_radius_m = radius;
  fix.diag.coarse_gsd_m = gsd_c;
  fix.diag.fine_gsd_m = gsd_f;

  // ---- coarse: whole frame against the whole search window ----
  auto t = Clock::now();
  const int win_c = int(std::ceil((diag_m + 2 * radius) / gsd_c)) + 8;
  fix.diag.coarse_window_px = win_c;
  const maps::MapWindow wc = map.window({req.predicted, gsd_c, 0.0, win_c, win_c});
  fix.diag.source_px_read += wc.source_px_read;
  if (wc.valid_fraction < o.min_map_valid_fraction)
    return finish(reject(fix, NoFixReason::kNoMapCoverage, "map window " + fmt(100 * wc.valid_fraction, 0) + "% valid"));
  FeatureField mfc;
  if (!extractor.extract(to_grey8(wc.image), wc.valid, gsd_c, mfc, why))
    return finish(reject(fix, NoFixReason::kBackendError, "map window: " + why));
  fix.diag.map_structure = mfc.mean_weight;
  fix.diag.ms_ortho = ms_since(t);

  struct Hyp {
    double yaw_offset_rad = 0;
    PeakInfo peak;
    Eigen::Vector2d nadir_px;  // in wc
  };
  bool have = false;
  Hyp best;
  const double cw = (win_c - 1) / 2.0;
  const std::vector<double> yaw_offsets_deg = yaw_hypotheses_deg(o, req.yaw_sigma_rad);
  for (double dyaw_deg : yaw_offsets_deg) {
    ++fix.diag.yaw_hypotheses;
    t = Clock::now();
    geo::EulerRad att = req.attitude;
    att.yaw += dyaw_deg * std::numbers::pi / 180.0;
    const GroundProjector proj(cam, att, req.height_agl_m, req.height_below);
    const OrthoImage ortho = orthorectify(grey, proj, gsd_c, int(2.0 * o.coarse_template_px));
    if (ortho.empty()) continue;
    FeatureField tf;
    if (!extractor.extract(ortho.image, ortho.valid, gsd_c, tf, why))
      return finish(reject(fix, NoFixReason::kBackendError, "frame: " + why));
    fix.diag.ms_ortho += ms_since(t);
    if (dyaw_deg == yaw_offsets_deg.front()) fix.diag.frame_structure = tf.mean_weight;
    if (tf.mean_weight < o.min_frame_structure)
      return finish(reject(fix, NoFixReason::kLowStructure, "frame structure " + fmt(tf.mean_weight, 3)));
    Cropped tc;
    if (!crop_to_valid(tf, tc)) return finish(reject(fix, NoFixReason::kBadInput, "orthorectified frame is empty"));
    t = Clock::now();
    cv::Mat score, overlap;
    masked_field_correlation(mfc.data, mfc.valid, tc.data, tc.valid, score, overlap);
    if (score.empty()) continue;
    // Score (x, y) puts the nadir at window pixel (x, y) + p0 - offset; keep positions within the radius.
    const Eigen::Vector2d p0 = ortho.en_m_to_pixel({0, 0}) - Eigen::Vector2d(tc.offset.x, tc.offset.y);
    cv::Mat disc = cv::Mat::zeros(score.size(), CV_8UC1);
    cv::circle(disc, cv::Point(int(std::lround(cw - p0.x())), int(std::lround(cw - p0.y()))),
               int(std::ceil(radius / gsd_c)) + 1, cv::Scalar(255), cv::FILLED);
    overlap.setTo(0, disc == 0);
    PeakInfo pk;
    const int excl = std::max(4, int(std::ceil(20.0 / gsd_c)));
    const bool found = find_peak(score, overlap, o.min_overlap, excl, pk);
    fix.diag.ms_coarse += ms_since(t);
    if (!found) continue;
    if (!have || pk.score > best.peak.score) {
      have = true;
      best.yaw_offset_rad = dyaw_deg * std::numbers::pi / 180.0;
      best.peak = pk;
      best.nadir_px = Eigen::Vector2d(pk.location.x, pk.location.y) + p0;
    }
    // Further headings only when this one is not convincing (they cost a correlation each).
    if (pk.score >= o.min_peak_score && pk.psr() >= o.min_peak_to_sidelobe && pk.uniqueness() >= o.min_uniqueness) break;
  }
  if (!have) return finish(reject(fix, NoFixReason::kNoMapCoverage, "frame and window do not overlap enough"));
  fix.diag.has_candidate = true;
  fix.diag.candidate = wc.pixel_to_latlon(best.nadir_px.x(), best.nadir_px.y());
  fix.diag.peak_score = best.peak.score;
  fix.diag.second_score = best.peak.second_score;
  fix.diag.uniqueness = best.peak.uniqueness();
  fix.diag.peak_to_sidelobe = best.peak.psr();
  if (best.peak.score < o.min_peak_score)
    return finish(reject(fix, NoFixReason::kWeakPeak, "peak " + fmt(best.peak.score, 3)));
  if (fix.diag.peak_to_sidelobe < o.min_peak_to_sidelobe)
    return finish(reject(fix, NoFixReason::kWeakPeak, "peak-to-sidelobe " + fmt(fix.diag.peak_to_sidelobe, 2)));
  if (fix.diag.uniqueness < o.min_uniqueness)
    return finish(reject(fix, NoFixReason::kAmbiguous, "uniqueness " + fmt(fix.diag.uniqueness, 3)));
  const geo::LatLon coarse_ll = fix.diag.candidate;
  // The fine stage orthorectifies around the coarse nadir, so the terrain moves there with it.
  double fine_height_m = req.height_agl_m;
  HeightBelow fine_below;
  if (req.height_below) {
    const geo::LocalFrame lf({req.predicted.lat_deg, req.predicted.lon_deg, 0.0});
    const Eigen::Vector3d ned = lf.to_ned({coarse_ll.lat_deg, coarse_ll.lon_deg, 0.0});
    const Eigen::Vector2d off_en(ned.y(), ned.x());
    fine_below = [below = req.height_below, off_en](const Eigen::Vector2d& en) { return below(en + off_en); };
    if (const double h = fine_below(Eigen::Vector2d::Zero()); std::isfinite(h) && h > 5.0) fine_height_m = h;
  }

  // ---- fine: independent patches around the coarse solution, then a robust similarity ----
  double rot_fit_seen_deg = std::nan("");
  auto fine_stage = [&](double yaw_off_rad, SatelliteFix f) -> SatelliteFix {
    t = Clock::now();
    geo::EulerRad att = req.attitude;
    att.yaw += yaw_off_rad;
    const GroundProjector proj(cam, att, fine_height_m, fine_below);
    const OrthoImage of = orthorectify(grey, proj, gsd_f, int(2.0 * o.coarse_template_px * gsd_c / gsd_f));
    FeatureField tff;
    if (of.empty() || !extractor.extract(of.image, of.valid, gsd_f, tff, why))
      return finish(reject(f, NoFixReason::kBackendError, "fine frame: " + why));
    Cropped tcf;
    if (!crop_to_valid(tff, tcf)) return finish(reject(f, NoFixReason::kBadInput, "fine frame empty"));
    const double half_diag_m = 0.5 * gsd_f * std::hypot(tcf.data.cols, tcf.data.rows);
    const int search_px = int(std::ceil(2.0 * gsd_c / gsd_f + 0.06 * half_diag_m / gsd_f)) + 2;
    const int win_f = int(std::ceil(std::hypot(tcf.data.cols, tcf.data.rows))) + 2 * search_px + 8;
    f.diag.fine_window_px = win_f;
    const maps::MapWindow wf = map.window({coarse_ll, gsd_f, 0.0, win_f, win_f});
    f.diag.source_px_read += wf.source_px_read;
    FeatureField mff;
    if (!extractor.extract(to_grey8(wf.image), wf.valid, gsd_f, mff, why))
      return finish(reject(f, NoFixReason::kBackendError, "fine window: " + why));
    const double cf = (win_f - 1) / 2.0;
    const Eigen::Vector2d p0f = of.en_m_to_pixel({0, 0});  // nadir in the uncropped fine ortho
    // Crop pixel (a, b) is predicted at window pixel (a, b) + shift.
    const Eigen::Vector2d shift = Eigen::Vector2d(cf, cf) - (p0f - Eigen::Vector2d(tcf.offset.x, tcf.offset.y));

    const int tw = tcf.data.cols, th = tcf.data.rows;
    // Patch centres on a grid in the image (so all land inside the footprint whatever the heading),
    // each a north-up square in the orthorectified frame.
    const int psz = std::max(16, int(std::lround(o.patch_size_rel * short_m / gsd_f)));
    std::vector<cv::Point2f> src, dst;
    const int nx = std::max(1, o.patch_grid_x), ny = std::max(1, o.patch_grid_y);
    for (int gy = 0; gy < ny; ++gy)
      for (int gx = 0; gx < nx; ++gx) {
        const auto g = proj.pixel_to_ground_en_m(
            cv::Point2d(cam.width_px * (gx + 0.5) / nx - 0.5, cam.height_px * (gy + 0.5) / ny - 0.5));
        if (!g) continue;
        const Eigen::Vector2d c = of.en_m_to_pixel(*g) - Eigen::Vector2d(tcf.offset.x, tcf.offset.y);
        const cv::Rect pr = cv::Rect(int(std::lround(c.x())) - psz / 2, int(std::lround(c.y())) - psz / 2, psz, psz) &
                            cv::Rect(0, 0, tw, th);
        if (pr.width < psz / 2 || pr.height < psz / 2) continue;
        const cv::Mat pv = tcf.valid(pr);
        if (cv::countNonZero(pv) < 0.6 * pr.area()) continue;
        const cv::Mat pd = tcf.data(pr);
        if (patch_strength(pd, pv) < o.patch_min_structure) continue;
        ++f.diag.patches_tried;
        const int px = int(std::lround(pr.x + shift.x())), py = int(std::lround(pr.y + shift.y()));
        const cv::Rect sr = cv::Rect(px - search_px, py - search_px, pr.width + 2 * search_px, pr.height + 2 * search_px) &
                            cv::Rect(0, 0, win_f, win_f);
        if (sr.width < pr.width + 2 || sr.height < pr.height + 2) continue;
        cv::Mat s, ov;
        masked_field_correlation(mff.data(sr), mff.valid(sr), pd, pv, s, ov);
        PeakInfo pk;
        if (!find_peak(s, ov, o.min_overlap, 2, pk) || pk.score < o.patch_min_score) continue;
        src.emplace_back(float(tcf.offset.x + pr.x + (pr.width - 1) / 2.0), float(tcf.offset.y + pr.y + (pr.height - 1) / 2.0));
        dst.emplace_back(float(sr.x + pk.location.x + (pr.width - 1) / 2.0), float(sr.y + pk.location.y + (pr.height - 1) / 2.0));
      }
    f.diag.ms_refine = ms_since(t);
    if (int(src.size()) < std::max(3, o.min_inliers))
      return finish(reject(f, NoFixReason::kGeometryRejected,
                           "only " + std::to_string(src.size()) + " of " + std::to_string(f.diag.patches_tried) +
                               " patches matched"));
    const double thr_px = o.ransac_threshold_m > 0 ? o.ransac_threshold_m / gsd_f : 1.5;
    std::vector<unsigned char> inl;
    const cv::Mat a = cv::estimateAffinePartial2D(src, dst, inl, cv::RANSAC, thr_px, 2000, 0.999, 10);
    if (a.empty()) return finish(reject(f, NoFixReason::kGeometryRejected, "no consistent similarity"));
    Eigen::Matrix<double, 2, 3> A;
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < 3; ++c) A(r, c) = a.at<double>(r, c);
    auto apply = [&](const Eigen::Vector2d& p) -> Eigen::Vector2d { return A.leftCols<2>() * p + A.col(2); };
    int n = 0;
    Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
    for (size_t i = 0; i < src.size(); ++i)
      if (inl[i]) ++n, centroid += Eigen::Vector2d(src[i].x, src[i].y);
    f.diag.patches_inliers = n;
    if (n < o.min_inliers || n < o.min_inlier_fraction * double(src.size()))
      return finish(reject(f, NoFixReason::kGeometryRejected,
                           std::to_string(n) + " of " + std::to_string(src.size()) + " patches agree"));
    centroid /= n;
    double res2 = 0, spread2 = 0;
    for (size_t i = 0; i < src.size(); ++i) {
      if (!inl[i]) continue;
      const Eigen::Vector2d s(src[i].x, src[i].y), d(dst[i].x, dst[i].y);
      res2 += (apply(s) - d).squaredNorm();
      spread2 += (s - centroid).squaredNorm();
    }
    f.diag.residual_rms_m = std::sqrt(res2 / n) * gsd_f;
    f.diag.inlier_spread_m = std::sqrt(spread2 / n) * gsd_f;
    f.diag.rotation_deg = std::atan2(A(1, 0), A(0, 0)) * 180.0 / std::numbers::pi + yaw_off_rad * 180.0 / std::numbers::pi;
    f.diag.scale = std::sqrt(std::abs(A.leftCols<2>().determinant()));
    const double rot_fit_deg = std::atan2(A(1, 0), A(0, 0)) * 180.0 / std::numbers::pi;
    rot_fit_seen_deg = rot_fit_deg;
    if (std::abs(rot_fit_deg) > o.max_rotation_deg)
      return finish(reject(f, NoFixReason::kGeometryRejected, "rotation " + fmt(rot_fit_deg, 1) + " deg"));
    if (std::abs(f.diag.scale - 1.0) > o.max_scale_dev)
      return finish(reject(f, NoFixReason::kGeometryRejected, "scale " + fmt(f.diag.scale, 3)));
    if (f.diag.inlier_spread_m < o.min_spread_rel * short_m)
      return finish(reject(f, NoFixReason::kGeometryRejected, "inliers bunched (" + fmt(f.diag.inlier_spread_m, 0) + " m)"));

    const Eigen::Vector2d nadir_w = apply(p0f);
    f.position = wf.pixel_to_latlon(nadir_w.x(), nadir_w.y());
    const double coarse_fine_m = geo::horizontal_error_m(coarse_ll, f.position);
    if (coarse_fine_m > 2.5 * gsd_c + 0.06 * half_diag_m)
      return finish(reject(f, NoFixReason::kGeometryRejected, "fine and coarse disagree by " + fmt(coarse_fine_m, 0) + " m"));
    f.diag.offset_from_prior_m = geo::horizontal_error_m(req.predicted, f.position);
    if (f.diag.offset_from_prior_m > radius + 2 * gsd_c)
      return finish(reject(f, NoFixReason::kGeometryRejected, "fix outside the search radius"));

    // Translation variance at the nadir from the similarity fit (lever arm from the patch centroid),
    // inflated for unmodelled correlation between patches, plus registration and map georeference.
    const double sigma2_px = res2 / std::max(1, 2 * n - 4);
    const double lever = spread2 > 0 ? (p0f - centroid).squaredNorm() / spread2 : 1.0;
    const double var_fit_m2 = sigma2_px * (1.0 / n + lever) * gsd_f * gsd_f;
    const double att_m = req.height_agl_m * std::max(0.0, req.attitude_sigma_rad);
    const double var = o.cov_inflation * var_fit_m2 + std::pow(o.registration_sigma_px * gsd_f, 2) +
                       std::pow(o.map_georef_sigma_m, 2) +
                       att_m * att_m;
    f.cov_ne_m2 = Eigen::Matrix2d::Identity() * var;
    for (size_t i = 0; i < src.size(); ++i) {
      if (!inl[i]) continue;
      const auto fpx = proj.ground_en_to_pixel(of.pixel_to_en_m(src[i].x, src[i].y));
      if (!fpx) continue;
      f.frame_px.push_back(*fpx);
      f.map_points.push_back(wf.pixel_to_latlon(dst[i].x, dst[i].y));
    }
    f.ok = true;
    f.reason = NoFixReason::kNone;
    f.detail = std::to_string(n) + "/" + std::to_string(src.size()) + " patches, peak " + fmt(best.peak.score, 3) +
                 ", uniqueness " + fmt(f.diag.uniqueness, 2);
    return finish(f);
  };
  SatelliteFix out = fine_stage(best.yaw_offset_rad, fix);
  // The coarse stage may take a heading one step from the best (it stops at the first convincing
  // peak); the fine fit then measures a rotation beyond its limit. Inside the sweep, that rotation
  // is the heading to use: once more, orthorectified with it.
  const double half_sweep_deg = std::abs(yaw_offsets_deg.back()) + 0.5 * o.yaw_step_deg;
  if (!out.ok && std::isfinite(rot_fit_seen_deg) && std::abs(rot_fit_seen_deg) > o.max_rotation_deg) {
    const double retry_deg = best.yaw_offset_rad * 180.0 / std::numbers::pi + rot_fit_seen_deg;
    if (std::abs(retry_deg) <= half_sweep_deg) {
      ++fix.diag.yaw_hypotheses;
      // The retry's work adds to the first fine stage's: the budget is charged both windows read.
      fix.diag.source_px_read = out.diag.source_px_read;
      out = fine_stage(retry_deg * std::numbers::pi / 180.0, fix);
    }
  }
  return out;
}

std::vector<double> yaw_hypotheses_deg(const CpuMatcherOptions& o, double yaw_sigma_rad) {
  const double sigma_deg = std::isfinite(yaw_sigma_rad) ? std::abs(yaw_sigma_rad) * 180.0 / std::numbers::pi : 0.0;
  const double half = std::min(o.max_yaw_sweep_deg, std::max(o.min_yaw_sweep_deg, o.yaw_sweep_sigmas * sigma_deg));
  std::vector<double> out{0.0};
  if (!(o.yaw_step_deg > 0)) return out;
  // One step apart out to min_yaw_sweep_deg, two steps apart beyond: a heading that far off is
  // found by a hypothesis within one step, and the fine stage's retry takes the rest (fewer
  // correlations for a wide sweep). A half-width just short of a step (rounding) still gets it.
  double d = o.yaw_step_deg;
  while (d <= half + 1e-6) {
    out.push_back(-d);
    out.push_back(d);
    d += d + 1e-6 < o.min_yaw_sweep_deg ? o.yaw_step_deg : 2.0 * o.yaw_step_deg;
  }
  return out;
}

SatelliteFix CpuSatelliteMatcher::match(const MatchRequest& request, const maps::MapSource& map) {
  try {
    return run_field_pipeline(request, map, o_, StructureFieldExtractor(o_.structure), name());
  } catch (const std::exception& e) {
    // OpenCV asserts on pathological inputs must not reach the caller.
    SatelliteFix f;
    f.t_frame_s = request.t_frame_s;
    f.diag.backend = name();
    return reject(f, NoFixReason::kBackendError, std::string("internal error: ") + e.what());
  }
}

}  // namespace orthonav::vision
