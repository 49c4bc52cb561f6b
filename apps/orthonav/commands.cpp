#include "commands.hpp"

#include <spdlog/spdlog.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

#include "config/sensor_file.hpp"
#include "dataset/dataset.hpp"
#include "maps/geo_raster.hpp"
#include "replay/replay.hpp"
#include "replay/vo_check.hpp"
#include "score/score.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;

namespace orthonav::app {

// "60:75" -> {60, 75}; throws CLI::ValidationError with the offending text.
std::pair<double, double> parse_span(const std::string& text, const std::string& option) {
  const auto colon = text.find(':');
  try {
    if (colon == std::string::npos) throw std::invalid_argument("no colon");
    size_t used = 0;
    const double a = std::stod(text.substr(0, colon), &used);
    const double b = std::stod(text.substr(colon + 1));
    if (!(b > a) || a < 0) throw std::invalid_argument("order");
    return {a, b};
  } catch (const std::exception&) {
    throw CLI::ValidationError(option, "'" + text + "' is not START:END in seconds with END > START >= 0");
  }
}

namespace {

constexpr const char* kDemoAttribution = "Imagery (c) swisstopo (SWISSIMAGE, Ftan)";

}  // namespace

// The repo's data/ folder, or the package's /usr/share/orthonav; ORTHONAV_DATA_DIR in the
// environment overrides both.
fs::path data_dir() {
  if (const char* env = std::getenv("ORTHONAV_DATA_DIR")) return env;
  if (fs::exists(ORTHONAV_DATA_DIR)) return ORTHONAV_DATA_DIR;
  return "/usr/share/orthonav";
}

namespace {

void print_report(const replay::ReplayReport& report) {
  if (report.frames_unreadable > 0) std::cout << "frames unreadable (skipped): " << report.frames_unreadable << "\n";
  if (!report.has_truth) {
    std::cout << "no ground truth in the dataset: estimates written, nothing to score\n";
  } else {
    std::cout << score::summary_text(report.score);
  }
  if (report.vo) {
    const auto& v = *report.vo;
    std::cout << "visual odometry: " << v.valid << " of " << v.frames << " frames (" << v.reacquired
              << " re-acquired by feature matching), " << v.lost << " lost, " << v.fused << " fused; roll/pitch from the filter on "
              << v.tilt_from_filter << ", from the autopilot on " << v.tilt_from_autopilot << "\n";
    char tilt[160];
    std::snprintf(tilt, sizeof tilt, "camera tilt off its mount (filter, at the end): roll %+.2f +- %.2f deg, pitch %+.2f +- %.2f deg\n",
                  v.camera_tilt_roll_deg, v.camera_tilt_roll_sigma_deg, v.camera_tilt_pitch_deg, v.camera_tilt_pitch_sigma_deg);
    std::cout << tilt;
    std::snprintf(tilt, sizeof tilt,
                  "autopilot slow roll/pitch error (filter, at the end): roll %+.2f +- %.2f deg, pitch %+.2f +- %.2f deg\n",
                  v.ahrs_tilt_roll_deg, v.ahrs_tilt_roll_sigma_deg, v.ahrs_tilt_pitch_deg, v.ahrs_tilt_pitch_sigma_deg);
    std::cout << tilt;
    std::snprintf(tilt, sizeof tilt, "camera exposure after its frame stamps (filter, at the end): %+.1f +- %.1f ms\n",
                  v.camera_time_offset_ms, v.camera_time_offset_sigma_ms);
    std::cout << tilt;
  }
  if (report.fixes) {
    const auto& f = *report.fixes;
    std::cout << "satellite matching: " << f.matches_tried << " tried, " << f.fixes << " fixes (" << f.fused
              << " fused, " << f.voted << " voted), false fixes (>30 m) " << f.false_fixes << " (" << f.false_fused
              << " fused), fix error median " << f.median_error_m << " m, p95 " << f.p95_error_m << " m, max "
              << f.max_error_m << " m; re-localization requests " << f.relocalization_requests << "\n";
    std::cout << "re-localization searches " << f.searches << ", re-anchored " << f.reanchored << ", time to re-anchor median "
              << f.reanchor_median_s << " s, max " << f.reanchor_max_s << " s (searches.csv)\n";
    std::cout << "cheap failure: " << f.texture_rejected << " keyframes rejected for lack of texture (not matched); "
              << "match budget: " << f.budget_deferred << " keyframes put off, " << f.budget_capped
              << " search keyframes given fewer regions; " << f.yaw_hypotheses << " coarse headings correlated\n";
    if (f.baseline) {
      const auto& b = *f.baseline;
      std::cout << "naive baseline on the same " << b.keyframes << " keyframes: ours " << b.ours_fixes << " fixes ("
                << b.ours_false << " false, median " << b.ours_median_error_m << " m, " << b.ours_ms_mean
                << " ms/keyframe); naive SIFT " << b.naive_fixes << " fixes (" << b.naive_false << " false, median "
                << b.naive_median_error_m << " m, " << b.naive_ms_mean << " ms/keyframe)\n";
    }
  }
  std::cout << "estimator: " << report.estimator_name << "\n";
  std::cout << "report: " << fs::absolute(report.out_dir).string() << "\n";
}

void add_sim_options(CLI::App* cmd, sim::SimConfig& cfg, std::vector<std::string>& blanks) {
  cmd->add_option("--seed", cfg.seed, "random seed (same seed, same dataset)");
  cmd->add_option("--duration-s", cfg.duration_s, "flight duration")->check(CLI::Range(5.0, 7200.0));
  cmd->add_option("--altitude-m", cfg.altitude_agl_m, "height above ground")->check(CLI::Range(50.0, 3000.0));
  cmd->add_option("--speed-mps", cfg.speed_mps, "airspeed")->check(CLI::Range(15.0, 35.0));
  cmd->add_option("--route", cfg.route_file, "waypoint CSV (lat_deg,lon_deg[,alt_agl_m]); default: automatic route")
      ->check(CLI::ExistingFile);
  cmd->add_option("--blank", blanks, "cloud-covered span START:END seconds (repeatable)");
  cmd->add_option("--season", cfg.season_strength, "seasonal/temporal change of the camera's view, 0..1")
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--geometric-change", cfg.geometric_change,
                  "content change in the camera's world: parcels moved, buildings built/demolished, trees "
                  "grown/cut, floods (0 none, 1 a few years, up to 3)")
      ->check(CLI::Range(0.0, 3.0));
  cmd->add_option("--wind-mps", cfg.wind_speed_mps, "wind speed")->check(CLI::Range(0.0, 25.0));
  cmd->add_option("--wind-from-deg", cfg.wind_from_deg, "direction the wind blows from");
  cmd->add_option("--ground-elevation-m", cfg.ground_elevation_m, "flat terrain height");
  cmd->add_option("--ahrs-yaw-bias-deg", cfg.ahrs_yaw_bias_deg,
                  "the autopilot's heading error at start (default: drawn, 2 deg sigma)")
      ->check(CLI::Range(-30.0, 30.0));
  cmd->add_option("--terrain", cfg.terrain_dem_path,
                  "the world's ground follows this DEM (GeoTIFF/VRT, e.g. SRTM; default: flat at --ground-elevation-m)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--relief-m", cfg.relief_rms_m, "synthetic smooth relief (RMS, m) no DEM knows, on top of the terrain");
  cmd->add_option("--relief-wavelength-m", cfg.relief_wavelength_m, "the relief's typical wavelength");
  cmd->add_option("--misregistration-m", cfg.misregistration_rms_m,
                  "the map warped against the world by a smooth field of this RMS per axis (two surveys)");
  cmd->add_option("--misregistration-wavelength-m", cfg.misregistration_wavelength_m, "the field's typical wavelength");
  cmd->add_option("--map-offset-m", cfg.map_offset_m, "a global offset of the map against the world, random direction");
  cmd->add_flag("--unknown-sensors", cfg.unknown_sensors,
                "draw sensor errors the estimator is not told (IMU/AHRS/baro noise, focal length, distortion, "
                "camera time offset, exposure)");
  cmd->add_option("--attitude-error-deg", cfg.attitude_error_deg,
                  "slow attitude errors the estimator is not told, sigma in deg: the camera mounted off the IMU's "
                  "axes (per axis) and a slow autopilot roll/pitch error (30 s correlation)")
      ->check(CLI::Range(0.0, 5.0));
  cmd->add_option("--ahrs-slow-tilt-deg", cfg.ahrs_slow_tilt_deg,
                  "the slow autopilot roll/pitch error's sigma on its own, deg (default: --attitude-error-deg)")
      ->check(CLI::Range(0.0, 5.0));
  cmd->add_option("--estimator-dem", cfg.estimator_dem_path, "the DEM written into flight.yaml for the estimator")
      ->check(CLI::ExistingFile);
}

sim::SimConfig demo_sim_config(const fs::path& out) {
  sim::SimConfig cfg;
  cfg.map_path = fs::absolute(data_dir() / "swissimage_ftan" / "ftan_0p41m.tif").string();
  cfg.route_file = (data_dir() / "demo_route.csv").string();
  cfg.seed = 7;
  cfg.duration_s = 180.0;
  cfg.altitude_agl_m = 400.0;
  cfg.speed_mps = 25.0;
  cfg.ground_elevation_m = 1650.0;
  cfg.season_strength = 1.0;
  cfg.blank_spans_s = {{100.0, 110.0}};
  cfg.out_dir = out / "dataset";
  cfg.name = "orthonav demo: Ftan, 3 min, 400 m AGL, 25 m/s";
  return cfg;
}

}  // namespace

void add_demo(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("demo", "simulate the bundled flight over the bundled orthophoto, replay and score it");
  auto out = std::make_shared<std::string>("orthonav-demo");
  auto cfg = std::make_shared<sim::SimConfig>();
  cmd->add_option("--out", *out, "output folder (dataset/ and report/ inside)");
  cmd->add_option("--seed", cfg->seed, "random seed")->default_val(7);
  cmd->add_option("--duration-s", cfg->duration_s, "flight duration")->default_val(180.0)->check(CLI::Range(5.0, 3600.0));
  auto map = std::make_shared<std::string>();
  cmd->add_option("--map", *map, "match against this map (e.g. an .mbtiles store imported from the bundled orthophoto) "
                                 "instead of the orthophoto the camera is rendered from")->check(CLI::ExistingFile);
  cmd->callback([&action, out, cfg, map] {
    action = [out, cfg, map] {
      sim::SimConfig c = demo_sim_config(*out);
      c.seed = cfg->seed;
      c.duration_s = cfg->duration_s;
      std::cout << "simulating " << c.duration_s << " s over " << c.map_path << " (seed " << c.seed << ")\n";
      const sim::SimSummary s = sim::simulate(c);
      std::cout << "dataset: " << s.frames << " frames, " << s.imu_samples << " IMU samples, " << s.distance_km
                << " km -> " << fs::absolute(s.out_dir).string() << "\n";
      replay::ReplayOptions opts;
      opts.title = c.name + "\n" + kDemoAttribution;
      opts.map_override = *map;
      const auto report = replay::replay_dataset(s.out_dir, fs::path(*out) / "report", opts);
      print_report(report);
      std::cout << kDemoAttribution << "\n";
      return 0;
    };
  });
}

void add_simulate(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("simulate", "simulate a flight over a georeferenced map and write a replay dataset");
  auto cfg = std::make_shared<sim::SimConfig>();
  auto blanks = std::make_shared<std::vector<std::string>>();
  auto out = std::make_shared<std::string>();
  cmd->add_option("--map", cfg->map_path, "imagery the estimator will match against (GeoTIFF/VRT)")
      ->required()->check(CLI::ExistingFile);
  cmd->add_option("--render-from", cfg->render_from_path, "imagery the camera sees (default: the map)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--out", *out, "dataset folder to write")->required();
  add_sim_options(cmd, *cfg, *blanks);
  cmd->callback([&action, cfg, blanks, out] {
    action = [cfg, blanks, out] {
      sim::SimConfig c = *cfg;
      for (const auto& b : *blanks) c.blank_spans_s.push_back(parse_span(b));
      c.out_dir = *out;
      // flight.yaml stores the map path; relative paths there are read against the dataset folder.
      c.map_path = fs::absolute(c.map_path).string();
      if (!c.render_from_path.empty()) c.render_from_path = fs::absolute(c.render_from_path).string();
      const sim::SimSummary s = sim::simulate(c);
      std::cout << "wrote " << s.frames << " frames, " << s.imu_samples << " IMU samples, " << s.distance_km
                << " km flown to " << fs::absolute(s.out_dir).string() << "\n";
      return 0;
    };
  });
}

void add_replay(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("replay", "run the estimator over a recorded or simulated flight and score it");
  auto dir = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto opts = std::make_shared<replay::ReplayOptions>();
  cmd->add_option("dataset", *dir, "dataset folder (flight.yaml + frames.csv, or geotagged JPEGs)")
      ->required()->check(CLI::ExistingDirectory);
  cmd->add_option("--map", opts->map_override, "map to match against instead of the dataset's")->check(CLI::ExistingFile);
  cmd->add_option("--dem", opts->dem_override, "terrain heights (GeoTIFF/VRT, metres, same reference as the altitudes) "
                                               "instead of the dataset's dem or flat ground")->check(CLI::ExistingFile);
  cmd->add_option("--out", *out, "where to write estimates and the report (default: <dataset>/replay)");
  cmd->add_option("--estimator", opts->estimator, "full (ESKF + VO + satellite matching) or dr (IMU baseline)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, replay::EstimatorKind>{
          {"full", replay::EstimatorKind::kFull}, {"dr", replay::EstimatorKind::kDeadReckoning}}));
  auto sensors = std::make_shared<std::string>();
  cmd->add_option("--sensors", *sensors, "sensor datasheet YAML the filter assumes (default: data/sensors/mems_default.yaml's values)")
      ->check(CLI::ExistingFile);
  cmd->add_flag("--compare-naive", opts->compare_naive,
                "also run the naive SIFT matcher on each keyframe (never fused) and compare hit rate, false fixes, time");
  auto row_args = std::make_shared<std::vector<std::string>>();
  cmd->add_option("--table-row", *row_args, "NAME FILE: append this flight's markdown summary row to FILE")
      ->expected(2);
  cmd->callback([&action, dir, out, opts, row_args, sensors] {
    action = [dir, out, opts, row_args, sensors] {
      if (!sensors->empty()) opts->sensors = config::load_sensor_datasheet(*sensors);
      const fs::path out_dir = out->empty() ? fs::path(*dir) / "replay" : fs::path(*out);
      const replay::ReplayReport report = replay::replay_dataset(*dir, out_dir, *opts);
      print_report(report);
      if (row_args->size() == 2) {
        const fs::path table = (*row_args)[1];
        const bool fresh = !fs::exists(table);
        std::ofstream t(table, std::ios::app);
        if (fresh) t << replay::table_header();
        t << replay::table_row((*row_args)[0], report);
        if (!t) throw std::runtime_error("cannot append to '" + table.string() + "'");
      }
      return 0;
    };
  });
}

void add_vo(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("vo", "run visual odometry alone over a flight or photo folder and score its drift "
                                       "against the flight's GPS/truth");
  auto dir = std::make_shared<std::string>();
  auto height = std::make_shared<double>(0.0);
  cmd->add_option("dataset", *dir, "dataset folder (flight.yaml + frames.csv, or geotagged JPEGs)")
      ->required()->check(CLI::ExistingDirectory);
  cmd->add_option("--first-height-m", *height,
                  "height above ground at the first frame (default: its altitude minus the ground elevation)")
      ->check(CLI::Range(1.0, 5000.0));
  cmd->callback([&action, dir, height] {
    action = [dir, height] {
      const dataset::Dataset ds = dataset::load_dataset(*dir);
      replay::VoCheckOptions o;
      if (*height > 0) o.first_height_agl_m = *height;
      const auto r = replay::check_vo(ds, dataset::load_truth(*dir), o);
      std::string causes;
      for (const auto& [cause, n] : r.losses) causes += (causes.empty() ? " (" : ", ") + cause + " " + std::to_string(n);
      if (!causes.empty()) causes += ")";
      std::cout << "frames " << r.frames << ", VO valid " << r.valid << " (" << r.reacquired
                << " re-acquired by feature matching), lost (bridged) " << r.lost << causes << "\n"
                << "VO ms/frame mean " << r.vo_ms_mean << ", max " << r.vo_ms_max << "\n"
                << "path " << r.path_length_m << " m; after alignment: ATE rms " << r.ate_rms_m << " m, final error "
                << r.final_error_m << " m = " << r.drift_percent << " % of distance; fitted scale " << r.fitted_scale
                << ", rotation " << r.fitted_rotation_deg << " deg\n"
                << (r.heading_chained ? std::string()
                                      : "anchored at the first frame only: final error " +
                                            std::to_string(r.anchored_final_error_m) + " m = " +
                                            std::to_string(r.anchored_drift_percent) + " % of distance\n")
                << "tracked segments " << r.segments << " (" << r.segment_length_m << " m): end error "
                << r.segment_drift_percent << " % of distance, fitted scale " << r.segment_scale_min << " .. "
                << r.segment_scale_max << "\n"
                << "(" << r.note << ")\n";
      return 0;
    };
  });
}

void add_score(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("score", "score estimates.csv of a run against a dataset's ground truth");
  auto run_dir = std::make_shared<std::string>();
  auto truth_dir = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto map = std::make_shared<std::string>();
  cmd->add_option("run", *run_dir, "folder with estimates.csv (and timings.json)")->required()->check(CLI::ExistingDirectory);
  cmd->add_option("--truth", *truth_dir, "dataset folder with truth.csv")->required()->check(CLI::ExistingDirectory);
  cmd->add_option("--out", *out, "report folder (default: the run folder)");
  cmd->add_option("--map", *map, "map drawn under the track")->check(CLI::ExistingFile);
  cmd->callback([&action, run_dir, truth_dir, out, map] {
    action = [run_dir, truth_dir, out, map] {
      const fs::path run(*run_dir);
      const auto estimates = score::read_estimates_csv(run / "estimates.csv");
      score::RunTimings timings;
      if (fs::exists(run / "timings.json")) timings = score::read_timings_json(run / "timings.json");
      const auto truth = dataset::load_truth(*truth_dir);
      if (truth.empty()) throw std::runtime_error(*truth_dir + ": no truth.csv (nor geotagged JPEGs) to score against");
      const score::Score s = score::compute_score(estimates, truth, timings);
      std::unique_ptr<maps::GeoRaster> raster;
      if (!map->empty()) raster = std::make_unique<maps::GeoRaster>(maps::GeoRaster::open(*map, maps::RasterOpenOptions{2.0, ""}));
      const fs::path out_dir = out->empty() ? run : fs::path(*out);
      score::write_report(out_dir, s, raster.get(), "orthonav score");
      std::cout << score::summary_text(s) << "report: " << fs::absolute(out_dir).string() << "\n";
      return 0;
    };
  });
}

}  // namespace orthonav::app
