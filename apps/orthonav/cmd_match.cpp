// `orthonav match`: one image against a georeferenced map around an approximate position; prints
// the fix, its covariance and the match diagnostics as JSON (optionally a picture of the matches).
// Exit code 0 = fix, 3 = no fix (the JSON says why), 1 = error.
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "dataset/dataset.hpp"
#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "vision/cpu_matcher.hpp"
#include "vision/learned_matcher.hpp"
#include "vision/synthetic_view.hpp"

namespace fs = std::filesystem;

namespace orthonav::app {

namespace {

struct MatchCli {
  std::string map_path, image_path, render_from, dataset_dir, backend = "cpu", model_path, picture;
  double lat = NAN, lon = NAN, sigma_m = 50.0, radius_m = 0.0, heading_deg = 0.0, roll_deg = 0.0, pitch_deg = 0.0;
  double height_m = 500.0, hfov_deg = 60.0, map_gsd_m = 0.0, prior_offset_east_m = 0.0, prior_offset_north_m = 0.0;
  int render_width = 960, render_height = 720;
};

// The matches drawn side by side: the frame on the left, the map around the fix (or the prior) on the
// right at the frame's ground resolution and heading, so the two look alike when the fix is right.
void draw_picture(const std::string& path, const cv::Mat& frame, const maps::MapSource& map, const vision::SatelliteFix& fix,
                  const geo::LatLon& prior, const geo::CameraModel& cam, const geo::EulerRad& att, double height_m) {
  cv::Mat left;
  if (frame.channels() == 1) cv::cvtColor(frame, left, cv::COLOR_GRAY2BGR);
  else left = frame.clone();
  const double gsd = height_m / std::max(1.0, cam.fx_px) * cam.width_px / left.cols;
  const geo::LatLon centre = fix.ok ? fix.position : prior;
  const maps::MapWindow w = map.window({centre, gsd, att.yaw, left.cols, left.rows});
  cv::Mat canvas(left.rows, 2 * left.cols, CV_8UC3, cv::Scalar::all(0));
  left.copyTo(canvas(cv::Rect(0, 0, left.cols, left.rows)));
  w.image.copyTo(canvas(cv::Rect(left.cols, 0, left.cols, left.rows)));
  for (std::size_t i = 0; i < fix.frame_px.size() && i < fix.map_points.size(); ++i) {
    const Eigen::Vector2d m = w.latlon_to_pixel(fix.map_points[i]);
    const cv::Point a(int(fix.frame_px[i].x * left.cols / cam.width_px), int(fix.frame_px[i].y * left.rows / cam.height_px));
    const cv::Point b(int(m.x()) + left.cols, int(m.y()));
    cv::circle(canvas, a, 8, cv::Scalar(0, 255, 255), 2);
    cv::circle(canvas, b, 8, cv::Scalar(0, 255, 255), 2);
    cv::line(canvas, a, b, cv::Scalar(0, 200, 0), 1, cv::LINE_AA);
  }
  const Eigen::Vector2d c = w.latlon_to_pixel(centre);
  cv::drawMarker(canvas, cv::Point(int(c.x()) + left.cols, int(c.y())), fix.ok ? cv::Scalar(0, 0, 255) : cv::Scalar(128, 128, 128),
                 cv::MARKER_CROSS, 30, 3);
  cv::putText(canvas, fix.ok ? "fix" : std::string("no fix: ") + vision::to_string(fix.reason), {10, 30},
              cv::FONT_HERSHEY_SIMPLEX, 0.9, cv::Scalar(0, 0, 255), 2);
  cv::putText(canvas, "map (heading-up, frame scale)", {left.cols + 10, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.9,
              cv::Scalar(0, 0, 255), 2);
  if (!cv::imwrite(path, canvas)) throw std::runtime_error("cannot write picture '" + path + "'");
}

int run_match(const MatchCli& c) {
  maps::RasterOpenOptions ro;
  ro.target_gsd_m = c.map_gsd_m;
  const maps::GeoRaster map = maps::GeoRaster::open(c.map_path, ro);

  geo::CameraModel cam;
  if (!c.dataset_dir.empty()) {
    cam = dataset::load_dataset(c.dataset_dir).flight.camera;
  } else {
    cam.width_px = c.render_width, cam.height_px = c.render_height;
    cam.fx_px = cam.fy_px = 0.5 * cam.width_px / std::tan(geo::deg2rad(c.hfov_deg) / 2);
    cam.cx_px = (cam.width_px - 1) / 2.0, cam.cy_px = (cam.height_px - 1) / 2.0;
    cam.q_cam_to_body = geo::CameraModel::nadir_mount();
  }
  const geo::EulerRad att{geo::deg2rad(c.roll_deg), geo::deg2rad(c.pitch_deg), geo::deg2rad(c.heading_deg)};
  const geo::LatLon position{c.lat, c.lon};
  if (!geo::is_valid(position)) throw CLI::ValidationError("--lat/--lon", "not a valid position");

  cv::Mat frame;
  if (!c.render_from.empty()) {
    // Self-check: what the camera would see at --lat/--lon, rendered from other (or the same) imagery.
    const maps::GeoRaster src = maps::GeoRaster::open(c.render_from, ro);
    frame = vision::render_view(src, cam, {position, att, c.height_m});
  } else {
    frame = cv::imread(c.image_path, cv::IMREAD_COLOR);
    if (frame.empty()) throw std::runtime_error("cannot read image '" + c.image_path + "'");
    if (!c.dataset_dir.empty() && (frame.cols != cam.width_px || frame.rows != cam.height_px) &&
        std::abs(double(frame.cols) / frame.rows - double(cam.width_px) / cam.height_px) > 0.01)
      throw std::runtime_error("image size does not match the dataset's camera");
    if (c.dataset_dir.empty()) {
      cam.width_px = frame.cols, cam.height_px = frame.rows;
      cam.fx_px = cam.fy_px = 0.5 * cam.width_px / std::tan(geo::deg2rad(c.hfov_deg) / 2);
      cam.cx_px = (cam.width_px - 1) / 2.0, cam.cy_px = (cam.height_px - 1) / 2.0;
    }
  }

  vision::MatchRequest req;
  req.image = frame;
  req.camera = cam;
  req.attitude = att;
  req.height_agl_m = c.height_m;
  req.predicted = geo::destination(geo::destination(position, 90.0, c.prior_offset_east_m), 0.0, c.prior_offset_north_m);
  req.predicted_cov_ne_m2 = Eigen::Matrix2d::Identity() * c.sigma_m * c.sigma_m;
  req.search_radius_override_m = c.radius_m;

  std::unique_ptr<vision::SatelliteMatcher> matcher;
  if (c.backend == "cpu") {
    matcher = std::make_unique<vision::CpuSatelliteMatcher>();
  } else if (c.backend == "naive") {
    matcher = std::make_unique<vision::NaiveSiftMatcher>();
  } else {
    vision::LearnedMatcherOptions lo;
    lo.model_path = c.model_path;
    auto m = std::make_unique<vision::OnnxDenseMatcher>(lo);
    if (!m->loaded()) throw std::runtime_error(m->load_error());
    matcher = std::move(m);
  }
  const vision::SatelliteFix fix = matcher->match(req, map);

  nlohmann::json j;
  j["fix"] = fix.ok;
  j["reason"] = vision::to_string(fix.reason);
  j["detail"] = fix.detail;
  j["backend"] = fix.diag.backend;
  j["prior"] = {{"lat_deg", req.predicted.lat_deg}, {"lon_deg", req.predicted.lon_deg}, {"sigma_m", c.sigma_m}};
  if (fix.ok) {
    j["lat_deg"] = fix.position.lat_deg;
    j["lon_deg"] = fix.position.lon_deg;
    j["cov_ne_m2"] = {{fix.cov_ne_m2(0, 0), fix.cov_ne_m2(0, 1)}, {fix.cov_ne_m2(1, 0), fix.cov_ne_m2(1, 1)}};
    j["sigma_m"] = std::sqrt(0.5 * fix.cov_ne_m2.trace());
    j["offset_from_prior_m"] = fix.diag.offset_from_prior_m;
    if (!c.render_from.empty()) j["error_vs_render_position_m"] = geo::horizontal_error_m(fix.position, position);
  }
  const auto& d = fix.diag;
  j["diagnostics"] = {{"search_radius_m", d.search_radius_m},   {"coarse_gsd_m", d.coarse_gsd_m},
                      {"fine_gsd_m", d.fine_gsd_m},             {"peak_score", d.peak_score},
                      {"second_score", d.second_score},         {"uniqueness", d.uniqueness},
                      {"peak_to_sidelobe", d.peak_to_sidelobe}, {"patches_tried", d.patches_tried},
                      {"patches_inliers", d.patches_inliers},   {"inlier_spread_m", d.inlier_spread_m},
                      {"residual_rms_m", d.residual_rms_m},     {"rotation_deg", d.rotation_deg},
                      {"scale", d.scale},                       {"frame_structure", d.frame_structure},
                      {"map_structure", d.map_structure},       {"ms_total", d.ms_total},
                      {"ms_ortho", d.ms_ortho},                 {"ms_coarse", d.ms_coarse},
                      {"ms_refine", d.ms_refine},               {"correspondences", fix.frame_px.size()}};
  nlohmann::json corr = nlohmann::json::array();
  for (std::size_t i = 0; i < fix.frame_px.size() && i < fix.map_points.size(); ++i)
    corr.push_back({{"frame_px", {fix.frame_px[i].x, fix.frame_px[i].y}},
                    {"map_lat_deg", fix.map_points[i].lat_deg},
                    {"map_lon_deg", fix.map_points[i].lon_deg}});
  j["correspondences"] = corr;
  if (!c.picture.empty()) {
    draw_picture(c.picture, frame, map, fix, req.predicted, cam, att, c.height_m);
    j["picture"] = fs::absolute(c.picture).string();
  }
  std::cout << j.dump(2) << "\n";
  return fix.ok ? 0 : 3;
}

}  // namespace

void add_match(CLI::App& app, Action& action) {
  auto c = std::make_shared<MatchCli>();
  CLI::App* cmd = app.add_subcommand("match", "match one image against a georeferenced map near a position (JSON out)");
  cmd->add_option("--map", c->map_path, "GeoTIFF/VRT to match against")->required()->check(CLI::ExistingFile);
  auto* img = cmd->add_option("--image", c->image_path, "nadir camera image")->check(CLI::ExistingFile);
  auto* rend = cmd->add_option("--render-from", c->render_from,
                               "instead of --image: render the view at --lat/--lon from this imagery (self-check)")
                   ->check(CLI::ExistingFile);
  img->excludes(rend);
  cmd->add_option("--lat", c->lat, "approximate latitude (deg)")->required();
  cmd->add_option("--lon", c->lon, "approximate longitude (deg)")->required();
  cmd->add_option("--sigma-m", c->sigma_m, "1-sigma of the approximate position")->check(CLI::Range(0.0, 5000.0));
  cmd->add_option("--radius-m", c->radius_m, "search radius (overrides 3 sigma + margin)")->check(CLI::Range(0.0, 5000.0));
  cmd->add_option("--heading-deg", c->heading_deg, "aircraft yaw (0 = image top is north)");
  cmd->add_option("--roll-deg", c->roll_deg, "aircraft roll");
  cmd->add_option("--pitch-deg", c->pitch_deg, "aircraft pitch");
  cmd->add_option("--height-m", c->height_m, "height above ground")->check(CLI::Range(5.0, 5000.0));
  cmd->add_option("--dataset", c->dataset_dir, "take the camera model from this replay dataset's flight.yaml")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--hfov-deg", c->hfov_deg, "horizontal field of view when no --dataset (pinhole, centred)")
      ->check(CLI::Range(5.0, 150.0));
  cmd->add_option("--render-size", c->render_width, "width of a rendered frame (4:3)")->check(CLI::Range(64, 4096));
  cmd->add_option("--map-gsd-m", c->map_gsd_m, "read the map at this resolution (saves memory on big mosaics)");
  cmd->add_option("--prior-offset-east-m", c->prior_offset_east_m, "with --render-from: displace the prior east");
  cmd->add_option("--prior-offset-north-m", c->prior_offset_north_m, "with --render-from: displace the prior north");
  cmd->add_option("--backend", c->backend, "cpu (default), naive (SIFT baseline) or onnx")
      ->check(CLI::IsMember({"cpu", "naive", "onnx"}));
  cmd->add_option("--model", c->model_path, "ONNX model for --backend onnx (see docs/learned_matcher.md)");
  cmd->add_option("--picture", c->picture, "write a PNG of the frame, the map and the matches");
  cmd->callback([c, &action, img, rend] {
    if (img->count() == 0 && rend->count() == 0) throw CLI::RequiredError("--image or --render-from");
    c->render_height = c->render_width * 3 / 4;
    action = [c] { return run_match(*c); };
  });
}

}  // namespace orthonav::app
