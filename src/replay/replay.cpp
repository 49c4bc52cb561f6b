#include "replay/replay.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <numbers>

#include "estimation/dead_reckoning.hpp"
#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tiled_map.hpp"
#include "pipeline/nav_pipeline.hpp"

namespace orthonav::replay {

namespace {

using Clock = std::chrono::steady_clock;

// Wall-clock accounting lives here, at the edge: the estimator itself never reads a clock.
class StageTimer {
 public:
  void add(const std::string& stage, Clock::duration d) {
    auto& s = stages_[stage];
    const double ms = std::chrono::duration<double, std::milli>(d).count();
    s.stage = stage;
    s.total_ms += ms;
    s.calls += 1;
    s.max_ms = std::max(s.max_ms, ms);
  }
  std::vector<score::StageTiming> result() const {
    std::vector<score::StageTiming> out;
    for (const auto& [name, s] : stages_) out.push_back(s);
    return out;
  }

 private:
  std::map<std::string, score::StageTiming> stages_;
};

score::Estimate to_record(const estimation::NavEstimate& e) {
  return {e.t_s, e.valid, e.position, e.horiz_sigma_m, e.source};
}

}  // namespace

std::unique_ptr<pipeline::NavPipeline> make_pipeline(const dataset::Dataset& ds,
                                                     std::shared_ptr<const maps::MapSource> map, bool compare_naive,
                                                     std::shared_ptr<const maps::Dem> dem,
                                                     const std::optional<estimation::SensorDatasheet>& sensors) {
  pipeline::PipelineConfig cfg;
  if (sensors) estimation::apply(*sensors, cfg.eskf);
  cfg.camera = ds.flight.camera;
  cfg.ground_elevation_m = ds.flight.ground_elevation_m;
  cfg.dem = std::move(dem);
  if (compare_naive) cfg.shadow_matcher = std::make_shared<vision::NaiveSiftMatcher>();
  return std::make_unique<pipeline::NavPipeline>(cfg, std::move(map));
}

namespace {

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

// Every fix the matcher produced, against the truth at its frame time (written to fixes.csv).
FixSummary summarize_fixes(const pipeline::NavPipeline& p, const std::vector<dataset::TruthRecord>& truth,
                           const std::filesystem::path& csv) {
  constexpr double kFalseFixM = 30.0;
  FixSummary s;
  s.matches_tried = static_cast<int>(p.stats().matches_tried);
  s.relocalization_requests = static_cast<int>(p.stats().relocalization_requests);
  s.budget_deferred = p.stats().budget_deferred;
  s.budget_capped = p.stats().budget_capped;
  s.texture_rejected = p.stats().texture_rejected;
  s.yaw_hypotheses = p.stats().yaw_hypotheses;
  std::ofstream out(csv);
  out << "t_s,lat_deg,lon_deg,sigma_m,fused,error_m\n";
  std::vector<double> errors;
  for (const auto& f : p.match_attempts()) {
    if (!f.ok && !f.voted) continue;
    const dataset::TruthRecord* tr = dataset::truth_at(truth, f.t_frame_s);
    if (!tr) continue;
    const double err = geo::distance_m(f.position, {tr->position.lat_deg, tr->position.lon_deg});
    ++s.fixes;
    if (f.fused) ++s.fused;
    if (f.voted) ++s.voted;
    if (err > kFalseFixM) {
      ++s.false_fixes;
      if (f.fused) ++s.false_fused;
    }
    errors.push_back(err);
    char line[160];
    std::snprintf(line, sizeof line, "%.6f,%.9f,%.9f,%.3f,%d,%.3f\n", f.t_frame_s, f.position.lat_deg,
                  f.position.lon_deg, f.sigma_m, f.fused ? 1 : 0, err);
    out << line;
  }
  // Re-localization searches and how long each took to re-anchor (searches.csv).
  {
    std::ofstream sc(csv.parent_path() / "searches.csv");
    sc << "started_s,reanchored_s,duration_s,why\n";
    std::vector<double> durations;
    for (const auto& sp : p.searches()) {
      ++s.searches;
      const bool done = std::isfinite(sp.reanchored_s);
      if (done) {
        ++s.reanchored;
        durations.push_back(sp.reanchored_s - sp.started_s);
      }
      char line[256];
      std::snprintf(line, sizeof line, "%.3f,%.3f,%.3f,\"%s\"\n", sp.started_s, done ? sp.reanchored_s : -1.0,
                    done ? sp.reanchored_s - sp.started_s : -1.0, sp.why.c_str());
      sc << line;
    }
    s.reanchor_median_s = percentile(durations, 0.5);
    s.reanchor_max_s = durations.empty() ? 0.0 : *std::max_element(durations.begin(), durations.end());
  }
  // Same keyframes, same requests: ours against the naive baseline.
  BaselineComparison b;
  std::vector<double> ours_err, naive_err;
  double ours_ms = 0, naive_ms = 0;
  for (const auto& a : p.match_attempts()) {
    if (!a.shadow_run) continue;
    const dataset::TruthRecord* rec = dataset::truth_at(truth, a.t_frame_s);
    if (!rec) continue;
    const geo::LatLon tr{rec->position.lat_deg, rec->position.lon_deg};
    ++b.keyframes;
    ours_ms += a.diag.ms_total;
    naive_ms += a.shadow_ms;
    if (a.ok) {
      const double e = geo::distance_m(a.position, tr);
      ++b.ours_fixes;
      b.ours_false += e > kFalseFixM;
      ours_err.push_back(e);
    }
    if (a.shadow_ok) {
      const double e = geo::distance_m(a.shadow_position, tr);
      ++b.naive_fixes;
      b.naive_false += e > kFalseFixM;
      naive_err.push_back(e);
    }
  }
  if (b.keyframes > 0) {
    b.ours_median_error_m = percentile(ours_err, 0.5);
    b.naive_median_error_m = percentile(naive_err, 0.5);
    b.ours_ms_mean = ours_ms / b.keyframes;
    b.naive_ms_mean = naive_ms / b.keyframes;
    s.baseline = b;
  }
  s.median_error_m = percentile(errors, 0.5);
  s.p95_error_m = percentile(errors, 0.95);
  s.max_error_m = errors.empty() ? 0.0 : *std::max_element(errors.begin(), errors.end());
  return s;
}

// Every match attempt with its diagnostics and, for fixes, the error against truth (matches.csv):
// the table to read when tuning the matcher or the re-localization search.
void write_match_attempts(const pipeline::NavPipeline& p, const std::vector<dataset::TruthRecord>& truth,
                          const std::filesystem::path& csv) {
  std::ofstream out(csv);
  out << "t_s,region_offset_m,search_radius_m,prior_error_m,heading_offset_deg,ok,fused,reason,error_m,sigma_m,"
         "peak,uniqueness,peak_to_sidelobe,inliers,patches,rotation_deg,scale,frame_structure,ms,"
         "naive_ok,naive_error_m,naive_ms,voted,yaw_hypotheses,coarse_px,fine_px,source_kpx,frame_kpx,ms_ortho,ms_coarse,ms_refine\n";
  for (const auto& a : p.match_attempts()) {
    const dataset::TruthRecord* rec = dataset::truth_at(truth, a.t_frame_s);
    const bool has_truth = rec != nullptr;
    const geo::LatLon tr = has_truth ? geo::LatLon{rec->position.lat_deg, rec->position.lon_deg} : geo::LatLon{};
    const double prior_err = has_truth ? geo::distance_m(a.searched_around, tr) : -1.0;
    const double err = has_truth && (a.ok || a.voted) ? geo::distance_m(a.position, tr) : -1.0;
    const auto& d = a.diag;
    const double naive_err = has_truth && a.shadow_ok ? geo::distance_m(a.shadow_position, tr) : -1.0;
    char line[640];
    std::snprintf(line, sizeof line,
                  "%.6f,%.1f,%.1f,%.2f,%.3f,%d,%d,%s,%.3f,%.3f,%.4f,%.4f,%.2f,%d,%d,%.3f,%.4f,%.4f,%.1f,%d,%.3f,%.1f,%d,%d,%d,%d,%.1f,%.1f,%.1f,%.1f,%.1f\n",
                  a.t_frame_s, a.region_offset_m, d.search_radius_m, prior_err, a.heading_offset_deg, a.ok ? 1 : 0,
                  a.fused ? 1 : 0, vision::to_string(a.reason), err, a.sigma_m, d.peak_score, d.uniqueness,
                  d.peak_to_sidelobe, d.patches_inliers, d.patches_tried, d.rotation_deg, d.scale, d.frame_structure,
                  d.ms_total, a.shadow_run ? (a.shadow_ok ? 1 : 0) : -1, naive_err, a.shadow_ms, a.voted ? 1 : 0,
                  d.yaw_hypotheses, d.coarse_window_px, d.fine_window_px, double(d.source_px_read) / 1e3,
                  double(d.frame_px) / 1e3, d.ms_ortho, d.ms_coarse, d.ms_refine);
    out << line;
  }
}

}  // namespace

RunResult run(const dataset::Dataset& ds, pipeline::Navigator& navigator) {
  RunResult result;
  StageTimer timer;
  const auto wall_start = Clock::now();

  const double t0 = ds.frames.empty() ? 0.0 : ds.frames.front().t_s;
  estimation::InitialFix fix;
  fix.t_s = ds.imu.empty() ? t0 : std::min(t0, ds.imu.front().t_s);
  fix.position = ds.flight.initial_fix;
  fix.sigma_h_m = ds.flight.initial_fix_sigma_m;
  fix.v_ned_mps = ds.flight.initial_v_ned_mps;
  navigator.initialize(fix);

  size_t next_imu = 0;
  for (const auto& frame : ds.frames) {
    auto t_start = Clock::now();
    for (; next_imu < ds.imu.size() && ds.imu[next_imu].t_s <= frame.t_s; ++next_imu) {
      const auto& s = ds.imu[next_imu];
      navigator.on_imu({s.t_s, s.gyro_radps, s.accel_mps2});
    }
    timer.add("imu", Clock::now() - t_start);

    if (frame.roll_deg && frame.pitch_deg && frame.yaw_deg) {
      navigator.on_attitude({frame.t_s, geo::deg2rad(*frame.roll_deg), geo::deg2rad(*frame.pitch_deg),
                             geo::deg2rad(*frame.yaw_deg)});
    }
    if (frame.alt_m) navigator.on_altitude({frame.t_s, *frame.alt_m});

    t_start = Clock::now();
    cv::Mat image;
    try {
      image = ds.load_image(frame);
    } catch (const dataset::DatasetError& e) {
      ++result.frames_unreadable;
      spdlog::warn("frame skipped: {}", e.what());
    }
    timer.add("decode", Clock::now() - t_start);

    t_start = Clock::now();
    if (!image.empty()) navigator.on_frame({frame.t_s, image});
    const auto estimate = navigator.estimate_at(frame.t_s);
    timer.add("estimate", Clock::now() - t_start);
    result.estimates.push_back(to_record(estimate));
  }

  result.timings.wall_s = std::chrono::duration<double>(Clock::now() - wall_start).count();
  result.timings.flight_duration_s = ds.frames.empty() ? 0.0 : ds.frames.back().t_s - ds.frames.front().t_s;
  result.timings.stages = timer.result();
  return result;
}

namespace {

// The matcher reads the map tile by tile with bounded memory (M4), from a store or a raster alike;
// a store's own corridor is preloaded as in flight.
std::shared_ptr<const maps::MapSource> open_replay_map(const std::string& path) {
  auto map = maps::open_tiled_map(path);
  if (path.ends_with(".mbtiles")) {
    if (const auto c = maps::MbtilesStore(path, maps::MbtilesStore::Mode::kReadOnly).corridor())
      map->preload_corridor(c->polyline, std::min(2000.0, c->buffer_m));
  }
  if (const auto ce90 = map->stated_accuracy_ce90_m())
    spdlog::info("map: {} (stated accuracy CE90 {:.1f} m: reference sigma {:.2f} m per axis)", map->description(), *ce90,
                 maps::ce90_to_sigma_per_axis_m(*ce90));
  else
    spdlog::info("map: {} (states no accuracy: the default reference sigma)", map->description());
  return map;
}

}  // namespace

ReplayReport replay_dataset(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir,
                            const ReplayOptions& options) {
  dataset::Dataset ds = dataset::load_dataset(dataset_dir);
  if (!options.map_override.empty()) ds.flight.map = std::filesystem::absolute(options.map_override).string();

  std::shared_ptr<const maps::MapSource> map;
  if (!ds.flight.map.empty() && options.estimator == EstimatorKind::kFull) {
    map = open_replay_map(ds.map_path().string());
  } else if (options.estimator == EstimatorKind::kFull) {
    spdlog::warn("no map for this dataset (give --map): running IMU + visual odometry only");
  }
  if (!options.dem_override.empty()) ds.flight.dem = std::filesystem::absolute(options.dem_override).string();
  std::shared_ptr<const maps::Dem> dem;
  if (!ds.flight.dem.empty()) {
    dem = std::make_shared<maps::Dem>(maps::Dem::open(ds.dem_path().string()));
    spdlog::info("terrain: {}", dem->description());
  }
  // The pipeline is held as itself (its statistics are read below), the baseline as a plain navigator.
  std::unique_ptr<pipeline::NavPipeline> nav;
  std::unique_ptr<pipeline::Navigator> baseline;
  if (options.estimator == EstimatorKind::kFull) {
    nav = make_pipeline(ds, map, options.compare_naive, dem, options.sensors);
  } else {
    baseline = std::make_unique<pipeline::FilterNavigator>(std::make_unique<estimation::DeadReckoningEstimator>());
  }
  pipeline::Navigator* navigator = nav ? static_cast<pipeline::Navigator*>(nav.get()) : baseline.get();
  spdlog::info("replay: {} frames, {} IMU samples, estimator: {}", ds.frames.size(), ds.imu.size(), navigator->name());
  RunResult run_result = run(ds, *navigator);
  if (const auto* tiled = dynamic_cast<const maps::TiledMap*>(map.get())) {
    const auto m = tiled->stats();
    spdlog::info("map: {} tile reads, {} decoded, {} decode errors, {:.0f} MB decoded in cache ({} evictions)", m.disk_reads,
                 m.decodes, m.decode_errors, static_cast<double>(m.cached_bytes) / 1e6, m.evictions);
  }
  if (nav) {
    const auto& st = nav->stats();
    run_result.timings.stages.push_back({"vo", st.vo_ms_total, st.frames, st.vo_ms_max});
    run_result.timings.stages.push_back({"match", st.match_ms_total, st.matches_tried, st.match_ms_max});
    for (const auto& e : nav->take_events()) spdlog::debug("pipeline: {}: {}", pipeline::to_string(e.kind), e.text);
    if (st.dem_misses > 0)
      spdlog::warn("the DEM had no height under {} positions: flat ground_elevation_m used there", st.dem_misses);
  }

  std::filesystem::create_directories(out_dir);
  score::write_estimates_csv(out_dir / "estimates.csv", run_result.estimates);
  score::write_timings_json(out_dir / "timings.json", run_result.timings);

  ReplayReport report;
  report.out_dir = out_dir;
  report.frames_unreadable = run_result.frames_unreadable;
  report.estimator_name = navigator->name();
  if (nav) {
    const auto& st = nav->stats();
    const Eigen::Vector2d tilt = nav->camera_tilt_rad() * (180.0 / std::numbers::pi);
    const Eigen::Vector2d tilt_sigma = nav->camera_tilt_sigma_rad() * (180.0 / std::numbers::pi);
    report.vo = VoSummary{st.frames,         st.vo_valid,         st.vo_reacquired, st.vo_lost,
                          st.vo_fused,       st.tilt_from_filter, st.tilt_from_autopilot,
                          tilt.x(),          tilt.y(),            tilt_sigma.x(),   tilt_sigma.y()};
    const Eigen::Vector2d ahrs = nav->ahrs_tilt_rad() * (180.0 / std::numbers::pi);
    const Eigen::Vector2d ahrs_sigma = nav->ahrs_tilt_sigma_rad() * (180.0 / std::numbers::pi);
    report.vo->ahrs_tilt_roll_deg = ahrs.x(), report.vo->ahrs_tilt_pitch_deg = ahrs.y();
    report.vo->ahrs_tilt_roll_sigma_deg = ahrs_sigma.x(), report.vo->ahrs_tilt_pitch_sigma_deg = ahrs_sigma.y();
    report.vo->camera_time_offset_ms = 1e3 * nav->camera_time_offset_s();
    report.vo->camera_time_offset_sigma_ms = 1e3 * nav->camera_time_offset_sigma_s();
  }

  // Truth is read only now, after the estimator is done with the flight.
  const auto truth = dataset::load_truth(dataset_dir);
  report.has_truth = !truth.empty();
  if (!report.has_truth) return report;

  report.score = score::compute_score(run_result.estimates, truth, run_result.timings);
  if (nav && map) {
    report.fixes = summarize_fixes(*nav, truth, out_dir / "fixes.csv");
    write_match_attempts(*nav, truth, out_dir / "matches.csv");
  }
  // The report background: the map read at 2 m (GDAL reads MBTiles stores too).
  const maps::GeoRaster* background = nullptr;
  std::unique_ptr<maps::GeoRaster> opened;
  if (!ds.flight.map.empty()) {
    try {
      opened = std::make_unique<maps::GeoRaster>(maps::GeoRaster::open(ds.map_path().string(), maps::RasterOpenOptions{2.0, ""}));
      background = opened.get();
    } catch (const maps::MapError& e) {
      spdlog::warn("report drawn without a map background: {}", e.what());
    }
  }
  score::write_report(out_dir, report.score, background, options.title.empty() ? ds.flight.name : options.title);
  return report;
}

std::string table_header() {
  return "| flight | frames | coverage | within 10/20/50 m | median | max | calib 1x/2x | fixes / tried (false) | "
         "fix error median/max | RTF |\n|---|---|---|---|---|---|---|---|---|---|\n";
}

std::string table_row(const std::string& name, const ReplayReport& r) {
  const auto& s = r.score;
  char line[640];
  if (!r.has_truth) return "| " + name + " | no truth |\n";
  const FixSummary f = r.fixes.value_or(FixSummary{});
  std::snprintf(line, sizeof line,
                "| %s | %d | %.1f %% | %.1f / %.1f / %.1f %% | %.1f m | %.1f m | %.0f / %.0f %% | %d / %d (%d) | %.1f / %.1f m | "
                "%.1fx |\n",
                name.c_str(), s.frames, 100 * s.coverage, 100 * s.within_10m, 100 * s.within_20m, 100 * s.within_50m,
                s.median_m, s.max_m, 100 * s.calib_1x, 100 * s.calib_2x, f.fixes, f.matches_tried, f.false_fixes,
                f.median_error_m, f.max_error_m, s.realtime_factor);
  return line;
}

}  // namespace orthonav::replay
