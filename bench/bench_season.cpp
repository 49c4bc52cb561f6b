// How hard the simulator's seasonal change makes matching: the naive matcher of MATCHING_NOTES.md
// (OpenCV SIFT 4000 features, Lowe ratio 0.8, RANSAC homography 5 px, frame centre projected) on
// camera frames rendered from the Ftan 0.41 m map with season strength 0 and 1, against windows of
// the unchanged map (prior +-30 m, 500 m window). Prints hit rates (within 20 m), wrong fixes and
// time per match. For contrast, a simple structure matcher (frame warped to the map with the prior
// pose, correlation of polarity-free gradient orientation) shows that the structure persists.
// Usage: bench_season [N=10] [map.vrt]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "sim/appearance.hpp"
#include "sim/camera.hpp"
#include "sim/random.hpp"
#include "sim/renderer.hpp"
#include "sim/route.hpp"
#include "sim/sensor.hpp"

using namespace orthonav;

namespace {

struct Query {
  geo::LatLon centre_truth;  // ground point at the image centre
  geo::LatLon prior;
  double yaw_rad, roll_rad, pitch_rad;
};

struct MatchResult {
  bool homography = false;
  int inliers = 0;
  double error_m = 1e9;
  double ms = 0.0;
};

MatchResult naive_match(const cv::Mat& query_bgr, const maps::MapWindow& window, const geo::LatLon& truth) {
  const auto t0 = std::chrono::steady_clock::now();
  cv::Mat q, m;
  cv::cvtColor(query_bgr, q, cv::COLOR_BGR2GRAY);
  cv::cvtColor(window.image, m, cv::COLOR_BGR2GRAY);
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(4000);
  std::vector<cv::KeyPoint> kq, km;
  cv::Mat dq, dm;
  sift->detectAndCompute(q, cv::noArray(), kq, dq);
  sift->detectAndCompute(m, window.valid, km, dm);
  MatchResult r;
  if (!dq.empty() && !dm.empty()) {
    cv::BFMatcher matcher(cv::NORM_L2);
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(dq, dm, knn, 2);
    std::vector<cv::Point2f> pq, pm;
    for (const auto& k : knn) {
      if (k.size() == 2 && k[0].distance < 0.8f * k[1].distance) {
        pq.push_back(kq[k[0].queryIdx].pt);
        pm.push_back(km[k[0].trainIdx].pt);
      }
    }
    if (pq.size() >= 4) {
      cv::Mat inlier_mask;
      const cv::Mat h = cv::findHomography(pq, pm, cv::RANSAC, 5.0, inlier_mask);
      if (!h.empty()) {
        r.homography = true;
        r.inliers = cv::countNonZero(inlier_mask);
        std::vector<cv::Point2f> c{{0.5f * static_cast<float>(q.cols - 1), 0.5f * static_cast<float>(q.rows - 1)}}, cm;
        cv::perspectiveTransform(c, cm, h);
        const geo::LatLon est = window.pixel_to_latlon(cm[0].x, cm[0].y);
        r.error_m = geo::is_valid(est) ? geo::distance_m(est, truth) : 1e9;
      }
    }
  }
  r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

// Doubled-angle gradient orientation weighted by magnitude: the same for an edge of either polarity.
void orientation_field(const cv::Mat& bgr, cv::Mat& c2, cv::Mat& s2) {
  cv::Mat g, gx, gy;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  g.convertTo(g, CV_32F, 1.0 / 255.0);
  cv::GaussianBlur(g, g, cv::Size(0, 0), 1.5);
  cv::Sobel(g, gx, CV_32F, 1, 0);
  cv::Sobel(g, gy, CV_32F, 0, 1);
  cv::Mat mag;
  cv::magnitude(gx, gy, mag);
  mag += 1e-4;
  c2 = (gx.mul(gx) - gy.mul(gy)) / mag;
  s2 = 2.0 * gx.mul(gy) / mag;
}

// The frame warped into the window with the prior pose (position off by the prior error), then the
// template's best shift in orientation correlation gives the position.
MatchResult structure_match(const cv::Mat& query_bgr, const maps::MapWindow& window, const geo::CameraModel& camera,
                            const sim::CameraPose& true_pose, const geo::LocalFrame& frame, const Eigen::Vector3d& prior_offset_ned,
                            const geo::LatLon& truth) {
  const auto t0 = std::chrono::steady_clock::now();
  sim::CameraPose assumed = true_pose;
  assumed.p_ned_m += prior_offset_ned;
  std::vector<cv::Point2f> from, to;
  for (int i = 0; i <= 4; ++i) {
    for (int j = 0; j <= 4; ++j) {
      const Eigen::Vector2d px((camera.width_px - 1) * i / 4.0, (camera.height_px - 1) * j / 4.0);
      const auto g = sim::ground_point(camera, assumed, px, 0.0);
      if (!g) continue;
      const geo::LatLonAlt lla = frame.from_ned(*g);
      const Eigen::Vector2d w = window.latlon_to_pixel({lla.lat_deg, lla.lon_deg});
      from.emplace_back(static_cast<float>(px.x()), static_cast<float>(px.y()));
      to.emplace_back(static_cast<float>(w.x()), static_cast<float>(w.y()));
    }
  }
  MatchResult r;
  const cv::Mat h = cv::findHomography(from, to, 0);
  cv::Mat warped;
  cv::warpPerspective(query_bgr, warped, h, window.image.size());
  const auto centre_px = sim::ground_point(camera, assumed, {camera.cx_px, camera.cy_px}, 0.0);
  const geo::LatLonAlt centre_lla = frame.from_ned(*centre_px);
  const Eigen::Vector2d cw = window.latlon_to_pixel({centre_lla.lat_deg, centre_lla.lon_deg});
  const int t = 360;
  const cv::Rect tmpl_rect(static_cast<int>(cw.x()) - t / 2, static_cast<int>(cw.y()) - t / 2, t, t);
  cv::Mat qc, qs, mc, ms;
  orientation_field(warped, qc, qs);
  orientation_field(window.image, mc, ms);
  cv::Mat resp_c, resp_s;
  cv::matchTemplate(mc, qc(tmpl_rect), resp_c, cv::TM_CCORR_NORMED);
  cv::matchTemplate(ms, qs(tmpl_rect), resp_s, cv::TM_CCORR_NORMED);
  cv::Point best;
  cv::minMaxLoc(resp_c + resp_s, nullptr, nullptr, nullptr, &best);
  const double du = best.x - tmpl_rect.x, dv = best.y - tmpl_rect.y;
  const geo::LatLon est = window.pixel_to_latlon(cw.x() + du, cw.y() + dv);
  r.homography = true;
  r.error_m = geo::distance_m(est, truth);
  r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  const int n = argc > 1 ? std::max(1, std::atoi(argv[1])) : 10;
  const std::string map_path =
      argc > 2 ? argv[2] : std::string(ORTHONAV_SHARED_DIR) + "/data/swissimage_ftan/half_0p41m/mosaic_0p41m.vrt";
  std::printf("bench_season: %d queries, map %s\n", n, map_path.c_str());
  const maps::GeoRaster map = maps::GeoRaster::open(map_path);
  const double height_m = 400.0;
  const geo::CameraModel camera = sim::make_nadir_camera(800, 600, 60.0);
  const double gsd_m = height_m / camera.fx_px;
  const int window_px = static_cast<int>(500.0 / gsd_m);

  // Query poses: random places well inside the imagery, random heading, near-nadir attitude.
  const sim::CoverageMap coverage({&map}, 10.0);
  sim::Rng rng(2024);
  std::vector<Query> queries;
  while (static_cast<int>(queries.size()) < n) {
    const auto p = coverage.sample_point(rng, 420.0);
    if (!p) break;
    Query q;
    q.centre_truth = *p;
    q.yaw_rad = rng.uniform(-std::numbers::pi, std::numbers::pi);
    q.roll_rad = geo::deg2rad(rng.uniform(-3.0, 3.0));
    q.pitch_rad = geo::deg2rad(rng.uniform(-1.0, 5.0));
    q.prior = geo::destination(*p, rng.uniform(0.0, 360.0), rng.uniform(0.0, 30.0 * std::sqrt(2.0)));
    queries.push_back(q);
  }

  std::printf("%-9s %6s %9s %12s %14s %10s %10s   %s\n", "season", "hits", "wrong", "median_err_m", "median_inliers",
              "ms/match", "season_s", "structure matcher: hits, ms/match");
  for (double strength : {0.0, 1.0}) {
    const auto ts = std::chrono::steady_clock::now();
    maps::GeoRaster seen = map;
    if (strength > 0.0) {
      sim::SeasonParams sp;
      sp.strength = strength;
      sp.seed = sim::derive_seed(7, "season");
      sp.gsd_m = map.native_gsd_m();
      seen = map.with_image(sim::apply_season(map.image(), map.valid_mask(), sp));
    }
    const double season_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count();
    const sim::SensorModel sensor(sim::SensorParams{}, cv::Size(camera.width_px, camera.height_px), 100.0, 11);
    int hits = 0, wrong = 0, structure_hits = 0;
    double structure_ms = 0.0;
    std::vector<double> errors;
    std::vector<int> inliers;
    double ms = 0.0;
    for (size_t i = 0; i < queries.size(); ++i) {
      const Query& q = queries[i];
      const geo::LocalFrame frame({q.centre_truth.lat_deg, q.centre_truth.lon_deg, 0.0});
      // Put the camera where its optical axis meets the ground at the query centre.
      sim::CameraPose pose = sim::camera_pose(camera, Eigen::Vector3d::Zero(),
                                              geo::quat_from_euler({q.roll_rad, q.pitch_rad, q.yaw_rad}));
      const Eigen::Vector3d axis = pose.q_cam_to_ned * Eigen::Vector3d::UnitZ();
      pose.p_ned_m = Eigen::Vector3d(-axis.x(), -axis.y(), -axis.z()) * (height_m / axis.z());
      const sim::Renderer renderer(seen, frame, camera, 0.0, 16);
      const cv::Mat frame_img = sensor.expose(renderer.render(pose).radiance_bgr, 10.0 * static_cast<double>(i),
                                              Eigen::Vector2d(0.3, 0.0), static_cast<int>(i));
      std::vector<uint8_t> jpeg;
      cv::imencode(".jpg", frame_img, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90});
      const cv::Mat query = cv::imdecode(jpeg, cv::IMREAD_COLOR);
      maps::WindowRequest req;
      req.center = q.prior;
      req.gsd_m = gsd_m;
      req.width_px = req.height_px = window_px;
      const maps::MapWindow window = map.window(req);
      if (std::getenv("BENCH_SEASON_DUMP")) {
        cv::imwrite("bench_season_s" + std::to_string(static_cast<int>(strength)) + "_" + std::to_string(i) + ".png", query);
        if (strength == 0.0) cv::imwrite("bench_season_map_" + std::to_string(i) + ".png", window.image);
      }
      const MatchResult r = naive_match(query, window, q.centre_truth);
      const Eigen::Vector3d prior_ned = frame.to_ned({q.prior.lat_deg, q.prior.lon_deg, 0.0});
      const MatchResult st = structure_match(query, window, camera, pose, frame, Eigen::Vector3d(prior_ned.x(), prior_ned.y(), 0.0),
                                             q.centre_truth);
      structure_ms += st.ms;
      if (st.error_m < 20.0) ++structure_hits;
      ms += r.ms;
      inliers.push_back(r.inliers);
      if (r.homography && r.error_m < 20.0) {
        ++hits;
        errors.push_back(r.error_m);
      } else if (r.homography) {
        ++wrong;
      }
    }
    std::sort(errors.begin(), errors.end());
    std::sort(inliers.begin(), inliers.end());
    const double median = errors.empty() ? -1.0 : errors[errors.size() / 2];
    std::printf("%-9.1f %3d/%-3zu %9d %12.2f %14d %10.0f %10.1f   %d/%zu, %.0f\n", strength, hits, queries.size(), wrong,
                median, inliers[inliers.size() / 2], ms / static_cast<double>(queries.size()), season_s, structure_hits,
                queries.size(), structure_ms / static_cast<double>(queries.size()));
  }
  std::printf("(wrong = a homography was found but its centre is >= 20 m off; the rest found none)\n");
  return 0;
}
