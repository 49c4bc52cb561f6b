// Shared helpers for the vision tests and benchmark: an in-memory map made of a plain image with
// lat/lon bounds (LEVIR crops, synthetic textures), the cross-date NAIP scenario generator and
// the standard test camera. Header-only; test code, not product code.
#pragma once

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "geo/attitude.hpp"
#include "geo/geo.hpp"
#include "maps/geo_raster.hpp"
#include "maps/map_source.hpp"
#include "vision/satellite_matcher.hpp"
#include "vision/synthetic_view.hpp"

namespace orthonav::vision::vtest {

#ifdef ORTHONAV_SOURCE_DIR
// The bundled Ftan 0.41 m orthophoto, opened once per test process.
inline const maps::GeoRaster& ftan_map() {
  static const maps::GeoRaster r =
      maps::GeoRaster::open(std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif");
  return r;
}
#endif

// A north-up image whose pixel centres span [top_left, bottom_right] linearly in lat/lon (EPSG:4326).
class ImageMapSource final : public maps::MapSource {
 public:
  ImageMapSource(cv::Mat bgr, geo::LatLon top_left, geo::LatLon bottom_right)
      : img_(std::move(bgr)), tl_(top_left), br_(bottom_right) {
    valid_ = cv::Mat(img_.size(), CV_8UC1, cv::Scalar(255));
  }
  std::string description() const override { return "in-memory image"; }
  maps::GeoBounds bounds() const override { return {br_.lat_deg, tl_.lat_deg, tl_.lon_deg, br_.lon_deg}; }
  double native_gsd_m() const override {
    const geo::LatLon c = bounds().center();
    const double dlon = (br_.lon_deg - tl_.lon_deg) / std::max(1, img_.cols - 1);
    return geo::distance_m(c, {c.lat_deg, c.lon_deg + dlon});
  }
  bool has_imagery_at(const geo::LatLon& p) const override { return bounds().contains(p); }
  maps::MapWindow window(const maps::WindowRequest& req) const override {
    maps::MapWindow w;
    w.request = req;
    w.image = cv::Mat::zeros(req.height_px, req.width_px, CV_8UC3);
    w.valid = cv::Mat::zeros(req.height_px, req.width_px, CV_8UC1);
    // Lat/lon is affine in tangent-plane metres over a window this small (sub-millimetre error).
    const geo::LatLon c = req.center;
    const geo::LatLon e1 = geo::destination(c, 90.0, 1.0), n1 = geo::destination(c, 0.0, 1.0);
    const double dlat_n = n1.lat_deg - c.lat_deg, dlon_e = e1.lon_deg - c.lon_deg;
    const double px_per_lon = (img_.cols - 1) / (br_.lon_deg - tl_.lon_deg);
    const double px_per_lat = (img_.rows - 1) / (tl_.lat_deg - br_.lat_deg);
    cv::Mat map_xy(req.height_px, req.width_px, CV_32FC2);
    for (int v = 0; v < req.height_px; ++v)
      for (int u = 0; u < req.width_px; ++u) {
        const Eigen::Vector2d en = w.pixel_to_en_m(u, v);
        const double lon = c.lon_deg + en.x() * dlon_e, lat = c.lat_deg + en.y() * dlat_n;
        map_xy.at<cv::Vec2f>(v, u) = cv::Vec2f(float((lon - tl_.lon_deg) * px_per_lon), float((tl_.lat_deg - lat) * px_per_lat));
      }
    const double ratio = req.gsd_m / native_gsd_m();
    cv::Mat src = img_;
    if (ratio > 1.5) cv::blur(img_, src, cv::Size(int(std::lround(ratio)) | 1, int(std::lround(ratio)) | 1));
    cv::remap(src, w.image, map_xy, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
    cv::remap(valid_, w.valid, map_xy, cv::noArray(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
    w.valid_fraction = cv::countNonZero(w.valid) / double(req.width_px * req.height_px);
    return w;
  }

 private:
  cv::Mat img_, valid_;
  geo::LatLon tl_, br_;
};

inline geo::CameraModel test_camera(int width = 960, int height = 720, double fx = 800.0) {
  geo::CameraModel c;
  c.width_px = width, c.height_px = height;
  c.fx_px = c.fy_px = fx;
  c.cx_px = (width - 1) / 2.0, c.cy_px = (height - 1) / 2.0;
  c.q_cam_to_body = geo::CameraModel::nadir_mount();
  return c;
}

// One matching trial: a camera frame rendered at the truth pose from the "query" imagery, a request
// carrying noisy autopilot attitude/height and a prior offset drawn from its own covariance.
struct Trial {
  geo::LatLon truth;
  MatchRequest request;
};

struct TrialOptions {
  double prior_sigma_m = 50.0;
  double yaw_sigma_deg = 3.0;       // autopilot heading error
  double tilt_sigma_deg = 2.0;      // true roll/pitch spread
  double tilt_error_deg = 0.3;      // autopilot roll/pitch error
  double height_error_rel = 0.03;
  double min_height_m = 600, max_height_m = 1000;
  double margin_frac = 0.2;         // keep truth this far (fraction of extent) from the raster edges
  double wrong_prior_min_m = 0.0;   // > 0: the prior is this far (or more) off -> no fix may be accepted
};

inline Trial make_trial(const maps::MapSource& query_imagery, const geo::CameraModel& cam, std::mt19937& rng,
                        const TrialOptions& o, double t_s = 0.0) {
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  const maps::GeoBounds b = query_imagery.bounds();
  Trial t;
  const double fy = o.margin_frac + (1 - 2 * o.margin_frac) * u01(rng), fx = o.margin_frac + (1 - 2 * o.margin_frac) * u01(rng);
  t.truth = {b.min_lat_deg + fy * (b.max_lat_deg - b.min_lat_deg), b.min_lon_deg + fx * (b.max_lon_deg - b.min_lon_deg)};
  const geo::EulerRad att{geo::deg2rad(o.tilt_sigma_deg * n01(rng)), geo::deg2rad(o.tilt_sigma_deg * n01(rng)),
                          2 * M_PI * u01(rng)};
  const double h = o.min_height_m + (o.max_height_m - o.min_height_m) * u01(rng);
  MatchRequest& r = t.request;
  r.t_frame_s = t_s;
  r.image = render_view(query_imagery, cam, {t.truth, att, h});
  r.camera = cam;
  r.attitude = {att.roll + geo::deg2rad(o.tilt_error_deg * n01(rng)), att.pitch + geo::deg2rad(o.tilt_error_deg * n01(rng)),
                att.yaw + geo::deg2rad(o.yaw_sigma_deg * n01(rng))};
  r.height_agl_m = h * (1 + o.height_error_rel * n01(rng));
  double de = o.prior_sigma_m * n01(rng), dn = o.prior_sigma_m * n01(rng);
  if (o.wrong_prior_min_m > 0) {
    const double a = 2 * M_PI * u01(rng), d = o.wrong_prior_min_m * (1 + 0.4 * u01(rng));
    de = d * std::sin(a), dn = d * std::cos(a);
  }
  r.predicted = geo::destination(geo::destination(t.truth, 90.0, de), 0.0, dn);
  r.predicted_cov_ne_m2 = Eigen::Matrix2d::Identity() * o.prior_sigma_m * o.prior_sigma_m;
  r.attitude_sigma_rad = geo::deg2rad(o.tilt_error_deg);
  return t;
}

struct RateCounter {
  int trials = 0, accepted = 0, hits = 0, false_fixes = 0, within_3sigma = 0;
  std::vector<double> errors_m;
  double ms_total = 0;
  // hit = accepted and within hit_radius_m of truth; any other accepted fix is a false fix.
  void add(const SatelliteFix& f, const geo::LatLon& truth, double hit_radius_m, bool any_fix_is_false = false) {
    ++trials;
    ms_total += f.diag.ms_total;
    if (!f.ok) return;
    ++accepted;
    const double e = geo::horizontal_error_m(f.position, truth);
    errors_m.push_back(e);
    const double sigma = std::sqrt(0.5 * f.cov_ne_m2.trace());
    if (e <= 3 * sigma) ++within_3sigma;
    if (!any_fix_is_false && e <= hit_radius_m) ++hits;
    else ++false_fixes;
  }
  double hit_rate() const { return trials ? double(hits) / trials : 0; }
  double median_error() const {
    if (errors_m.empty()) return 0;
    std::vector<double> e = errors_m;
    std::nth_element(e.begin(), e.begin() + long(e.size() / 2), e.end());
    return e[e.size() / 2];
  }
};

}  // namespace orthonav::vision::vtest
