#include "replay/replay.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <map>

#include "estimation/dead_reckoning.hpp"
#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"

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

std::unique_ptr<estimation::Estimator> make_default_estimator() {
  return std::make_unique<estimation::DeadReckoningEstimator>();
}

RunResult run(const dataset::Dataset& ds, estimation::Estimator& estimator) {
  RunResult result;
  StageTimer timer;
  const auto wall_start = Clock::now();

  const double t0 = ds.frames.empty() ? 0.0 : ds.frames.front().t_s;
  estimation::InitialFix fix;
  fix.t_s = ds.imu.empty() ? t0 : std::min(t0, ds.imu.front().t_s);
  fix.position = ds.flight.initial_fix;
  fix.sigma_h_m = ds.flight.initial_fix_sigma_m;
  fix.v_ned_mps = ds.flight.initial_v_ned_mps;
  estimator.initialize(fix);

  size_t next_imu = 0;
  for (const auto& frame : ds.frames) {
    auto t_start = Clock::now();
    for (; next_imu < ds.imu.size() && ds.imu[next_imu].t_s <= frame.t_s; ++next_imu) {
      const auto& s = ds.imu[next_imu];
      estimator.on_imu({s.t_s, s.gyro_radps, s.accel_mps2});
    }
    timer.add("imu", Clock::now() - t_start);

    if (frame.roll_deg && frame.pitch_deg && frame.yaw_deg) {
      estimator.on_attitude({frame.t_s, geo::deg2rad(*frame.roll_deg), geo::deg2rad(*frame.pitch_deg),
                             geo::deg2rad(*frame.yaw_deg)});
    }
    if (frame.alt_m) estimator.on_altitude({frame.t_s, *frame.alt_m});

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
    if (!image.empty()) estimator.on_frame({frame.t_s, image});
    const auto estimate = estimator.estimate_at(frame.t_s);
    timer.add("estimate", Clock::now() - t_start);
    result.estimates.push_back(to_record(estimate));
  }

  result.timings.wall_s = std::chrono::duration<double>(Clock::now() - wall_start).count();
  result.timings.flight_duration_s = ds.frames.empty() ? 0.0 : ds.frames.back().t_s - ds.frames.front().t_s;
  result.timings.stages = timer.result();
  return result;
}

ReplayReport replay_dataset(const std::filesystem::path& dataset_dir, const std::filesystem::path& out_dir,
                            const ReplayOptions& options) {
  dataset::Dataset ds = dataset::load_dataset(dataset_dir);
  if (!options.map_override.empty()) ds.flight.map = std::filesystem::absolute(options.map_override).string();

  auto estimator = make_default_estimator();
  spdlog::info("replay: {} frames, {} IMU samples, estimator: {}", ds.frames.size(), ds.imu.size(), estimator->name());
  RunResult run_result = run(ds, *estimator);

  std::filesystem::create_directories(out_dir);
  score::write_estimates_csv(out_dir / "estimates.csv", run_result.estimates);
  score::write_timings_json(out_dir / "timings.json", run_result.timings);

  ReplayReport report;
  report.out_dir = out_dir;
  report.frames_unreadable = run_result.frames_unreadable;

  // Truth is read only now, after the estimator is done with the flight.
  const auto truth = dataset::load_truth(dataset_dir);
  report.has_truth = !truth.empty();
  if (!report.has_truth) return report;

  report.score = score::compute_score(run_result.estimates, truth, run_result.timings);
  std::unique_ptr<maps::GeoRaster> map;
  if (!ds.flight.map.empty()) {
    try {
      map = std::make_unique<maps::GeoRaster>(maps::GeoRaster::open(ds.map_path().string(), {.target_gsd_m = 2.0}));
    } catch (const maps::MapError& e) {
      spdlog::warn("report drawn without a map background: {}", e.what());
    }
  }
  score::write_report(out_dir, report.score, map.get(), options.title.empty() ? ds.flight.name : options.title);
  return report;
}

}  // namespace orthonav::replay
