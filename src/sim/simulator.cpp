#include "sim/simulator.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <optional>
#include <regex>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "dataset/dataset.hpp"
#include "maps/dem.hpp"
#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "sim/camera.hpp"
#include "sim/imu.hpp"
#include "sim/random.hpp"
#include "sim/renderer.hpp"
#include "sim/terrain.hpp"
#include "sim/route.hpp"
#include "sim/geometric_change.hpp"
#include "sim/sensor.hpp"
#include "sim/trajectory.hpp"
#include "sim/unknown_sensors.hpp"

namespace orthonav::sim {

namespace {

void validate(const SimConfig& c) {
  auto bad = [](const std::string& what) { throw SimError(what); };
  if (c.map_path.empty()) bad("no map given (--map): give the GeoTIFF/VRT the estimator will match against");
  if (c.out_dir.empty()) bad("no output folder given (--out)");
  if (!(c.duration_s > 0.0 && c.duration_s <= 3.0 * 3600.0)) bad("--duration must be in (0, 10800] seconds");
  if (!(c.altitude_agl_m >= 30.0 && c.altitude_agl_m <= 3000.0)) bad("--altitude must be between 30 and 3000 m above ground");
  if (!std::isfinite(c.speed_mps)) bad("--speed must be a number (m/s)");
  if (!(c.frame_rate_hz > 0.0 && c.frame_rate_hz <= 30.0)) bad("--frame-rate must be in (0, 30] Hz");
  if (!(c.imu_rate_hz >= 50.0 && c.imu_rate_hz <= 2000.0)) bad("--imu-rate must be between 50 and 2000 Hz");
  if (c.imu_rate_hz < 4.0 * c.frame_rate_hz) bad("the IMU rate must be at least 4 times the frame rate");
  if (!(c.wind_speed_mps >= 0.0) || !std::isfinite(c.wind_from_deg)) bad("--wind must be a speed >= 0 m/s and a direction in degrees");
  if (c.wind_speed_mps > 0.6 * std::clamp(c.speed_mps, 15.0, 35.0)) {
    bad("--wind speed must stay below 60 % of the airspeed, or the aircraft cannot hold its route");
  }
  if (!std::isfinite(c.ground_elevation_m) || std::abs(c.ground_elevation_m) > 9000.0) bad("--ground-elevation must be a height in metres");
  if (!(c.season_strength >= 0.0 && c.season_strength <= 1.5)) bad("--season must be between 0 and 1.5");
  if (!(c.geometric_change >= 0.0 && c.geometric_change <= 3.0)) bad("--geometric-change must be between 0 and 3");
  if (c.image_width_px < 64 || c.image_height_px < 64 || c.image_width_px > 8192 || c.image_height_px > 8192) {
    bad("image size must be between 64 and 8192 pixels per side");
  }
  if (!(c.hfov_deg >= 10.0 && c.hfov_deg <= 120.0)) bad("--hfov must be between 10 and 120 degrees");
  for (const auto& [a, b] : c.blank_spans_s) {
    if (!(std::isfinite(a) && std::isfinite(b) && b > a)) bad("each blank span must be start,end seconds with end > start");
  }
  if (!(c.relief_rms_m >= 0.0 && c.relief_rms_m <= 500.0)) bad("--relief-m must be between 0 and 500 m");
  if (!(c.attitude_error_deg >= 0.0 && c.attitude_error_deg <= 5.0)) bad("--attitude-error-deg must be between 0 and 5 deg");
  if (!(c.ahrs_slow_tilt_deg <= 5.0)) bad("--ahrs-slow-tilt-deg must be at most 5 deg");
  if (!(c.relief_wavelength_m >= 20.0 && c.relief_wavelength_m <= 1e5)) bad("--relief-wavelength-m must be 20 m or more");
  if (!(c.misregistration_rms_m >= 0.0 && c.misregistration_rms_m <= 100.0)) bad("--misregistration-m must be between 0 and 100 m");
  if (!(c.misregistration_wavelength_m >= 20.0 && c.misregistration_wavelength_m <= 1e5))
    bad("--misregistration-wavelength-m must be 20 m or more");
  if (!(c.map_offset_m >= 0.0 && c.map_offset_m <= 500.0)) bad("--map-offset-m must be between 0 and 500 m");
}

maps::GeoRaster open_raster(const std::string& path, const std::string& option, double target_gsd_m) {
  maps::RasterOpenOptions opt;
  opt.target_gsd_m = target_gsd_m;
  try {
    return maps::GeoRaster::open(path, opt);
  } catch (const maps::MapError& e) {
    throw SimError(option + ": " + e.what());
  }
}

std::string frame_name(int index) {
  std::ostringstream s;
  s << "frames/" << std::setw(6) << std::setfill('0') << index << ".jpg";
  return s.str();
}

// Frames of an earlier run would otherwise linger beside the new ones.
void remove_stale_frames(const std::filesystem::path& frames_dir) {
  static const std::regex pattern("[0-9]{6}\\.jpg");
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(frames_dir, ec)) {
    if (entry.is_regular_file() && std::regex_match(entry.path().filename().string(), pattern)) {
      std::filesystem::remove(entry.path(), ec);
    }
  }
}

std::string fmt(double v, int precision = 3) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(precision) << v;
  return s.str();
}

}  // namespace

SimSummary simulate(const SimConfig& c) {
  validate(c);
  const geo::CameraModel camera = make_nadir_camera(c.image_width_px, c.image_height_px, c.hfov_deg);
  const std::string render_path = c.render_from_path.empty() ? c.map_path : c.render_from_path;

  // Route file first: its altitudes set the finest ground resolution the camera will see.
  std::vector<Waypoint> route;
  if (!c.route_file.empty()) route = parse_route_file(c.route_file);
  double min_alt = c.altitude_agl_m;
  for (const Waypoint& wp : route) min_alt = std::min(min_alt, wp.alt_agl_m.value_or(c.altitude_agl_m));
  // Reading a much finer raster than the camera resolves only costs time: read it at ~0.7x the
  // camera's finest ground sample (the mip pyramid still averages properly from there).
  const double camera_gsd_min_m = min_alt / camera.fx_px;
  maps::GeoRaster render = open_raster(render_path, c.render_from_path.empty() ? "--map" : "--render-from",
                                       0.7 * camera_gsd_min_m);
  std::optional<maps::GeoRaster> map_raster;
  if (!c.render_from_path.empty() && c.render_from_path != c.map_path) {
    // Only its coverage matters here.
    map_raster = open_raster(c.map_path, "--map", std::max(2.0, 4.0 * camera_gsd_min_m));
  }
  GeometricChangeReport change;
  render = changed_world(render, c.geometric_change, c.season_strength, c.seed, &change);
  std::vector<const maps::GeoRaster*> coverage_rasters{&render};
  if (map_raster) coverage_rasters.push_back(&*map_raster);
  const CoverageMap coverage(coverage_rasters, std::clamp(4.0 * render.native_gsd_m(), 5.0, 20.0));

  FlightSetup setup;
  setup.params.airspeed_command_mps = std::clamp(c.speed_mps, setup.params.limits.min_airspeed_mps,
                                                 setup.params.limits.max_airspeed_mps);
  setup.params.wind = WindModel(c.wind_speed_mps, c.wind_from_deg, 0.3 + 0.1 * c.wind_speed_mps, derive_seed(c.seed, "wind"));
  setup.alt_agl_m = c.altitude_agl_m;
  setup.ground_elevation_m = c.ground_elevation_m;
  setup.duration_s = c.duration_s;
  setup.imu_rate_hz = c.imu_rate_hz;
  setup.camera = camera;
  constexpr double kExposureS = 0.003;
  for (int n = 0;; ++n) {
    // Half a frame interval in, so every exposure lies inside [0, duration].
    const double t = (n + 0.5) / c.frame_rate_hz;
    if (t + 0.5 * kExposureS > c.duration_s) break;
    setup.frame_times_s.push_back(t);
  }
  if (setup.frame_times_s.empty()) throw SimError("--duration is shorter than one frame interval");

  const bool automatic = route.empty();
  std::string route_note;
  if (automatic) {
    const PlannedRoute planned = plan_automatic_route(coverage, setup, derive_seed(c.seed, "route"));
    route = planned.route;
    setup.params.guidance = planned.guidance;
    route_note = "automatic (" + std::to_string(route.size()) + " items, bank command limit " +
                 fmt(geo::rad2deg(planned.guidance.max_bank_command_rad), 0) + " deg)";
  } else {
    route_note = "from " + c.route_file + " (" + std::to_string(route.size()) + " waypoints)";
  }
  const geo::LocalFrame frame = flight_frame(route, c.ground_elevation_m);
  const Trajectory traj = fly_route(route, setup);

  // What the estimator is not told (drawn from its own seed stream: the other streams stay the same).
  const UnknownSensors unknown =
      c.unknown_sensors ? UnknownSensors::draw(derive_seed(c.seed, "unknown-sensors")) : UnknownSensors{};
  ImuNoiseModel imu_model = ImuNoiseModel::mems();
  if (c.unknown_sensors) {
    const double k = unknown.imu_noise_scale;
    imu_model.gyro_noise_density_radps_per_rthz *= k;
    imu_model.gyro_bias_instability_radps *= k;
    imu_model.gyro_turn_on_bias_sigma_radps *= k;
    imu_model.accel_noise_density_mps2_per_rthz *= k;
    imu_model.accel_bias_instability_mps2 *= k;
    imu_model.accel_turn_on_bias_sigma_mps2 *= k;
  }
  // The camera that takes the pictures; flight.yaml gets the calibrated (nominal) one.
  geo::CameraModel true_camera = camera;
  if (c.unknown_sensors) {
    true_camera.fx_px *= unknown.focal_scale;
    true_camera.fy_px *= unknown.focal_scale;
    true_camera.distortion[0] += unknown.k1_delta;
    true_camera.distortion[1] += unknown.k2_delta;
  }
  Rng jitter_rng(derive_seed(c.seed, "exposure-jitter"));
  AttitudeErrors attitude_errors = AttitudeErrors::draw(c.attitude_error_deg, derive_seed(c.seed, "camera-mount"));
  if (c.ahrs_slow_tilt_deg >= 0.0) attitude_errors.sigma_rad = geo::deg2rad(c.ahrs_slow_tilt_deg);
  const Eigen::Quaterniond q_mount_error = attitude_errors.q_mount_error();
  // The attitude the camera is mounted on: the IMU's body turned by the mount error.
  auto camera_body = [&q_mount_error](const Pose& p) -> Eigen::Quaterniond { return p.q_body_to_ned * q_mount_error; };

  // IMU over [0, duration].
  const std::vector<dataset::ImuSample> imu = add_imu_errors(exact_imu(traj), imu_model, derive_seed(c.seed, "imu"));

  std::error_code ec;
  std::filesystem::create_directories(c.out_dir / "frames", ec);
  if (ec) throw SimError("cannot create output folder " + (c.out_dir / "frames").string() + ": " + ec.message());
  remove_stale_frames(c.out_dir / "frames");
  dataset::write_imu_csv(c.out_dir / "imu.csv", imu);

  // The world: terrain (DEM and/or synthetic relief) over the render raster's extent, and the map's
  // misregistration against it.
  std::optional<maps::Dem> world_dem;
  if (!c.terrain_dem_path.empty()) {
    try {
      world_dem.emplace(maps::Dem::open(c.terrain_dem_path));
    } catch (const maps::MapError& e) {
      throw SimError(std::string("--terrain: ") + e.what());
    }
  }
  const SmoothField relief(c.relief_rms_m, c.relief_wavelength_m, derive_seed(c.seed, "relief"));
  Eigen::Vector2d lo(1e18, 1e18), hi(-1e18, -1e18);
  {
    const maps::GeoBounds b = render.bounds();
    for (double lat : {b.min_lat_deg, b.max_lat_deg})
      for (double lon : {b.min_lon_deg, b.max_lon_deg}) {
        const Eigen::Vector3d p = frame.to_ned({lat, lon, c.ground_elevation_m});
        lo = lo.cwiseMin(p.head<2>());
        hi = hi.cwiseMax(p.head<2>());
      }
  }
  const double margin = 500.0;
  Terrain terrain = Terrain::from_world(frame, c.ground_elevation_m, world_dem ? &*world_dem : nullptr, relief,
                                        lo.x() - margin, lo.y() - margin, hi.x() - lo.x() + 2 * margin,
                                        hi.y() - lo.y() + 2 * margin);
  const Misregistration misreg =
      Misregistration::draw(c.misregistration_rms_m, c.misregistration_wavelength_m, c.map_offset_m, c.seed);
  const double terrain_top_m = -terrain.min_down_m() + c.ground_elevation_m;
  const Renderer renderer(render, frame, true_camera, terrain, misreg, 16);
  SensorParams sensor_params;
  if (c.unknown_sensors) sensor_params.exposure_s = unknown.exposure_s;
  const SensorModel sensor(sensor_params, cv::Size(camera.width_px, camera.height_px), c.duration_s,
                           derive_seed(c.seed, "sensor"));
  TelemetryNoiseModel telemetry_model;
  if (c.unknown_sensors) {
    telemetry_model.yaw_bias_turn_on_sigma_rad *= unknown.ahrs_heading_scale;
    telemetry_model.yaw_bias_random_walk_rad_per_rts *= unknown.ahrs_heading_scale;
    telemetry_model.baro_drift_random_walk_m_per_rts *= unknown.baro_drift_scale;
  }
  telemetry_model.roll_pitch_slow_sigma_rad = attitude_errors.sigma_rad;
  if (c.ahrs_yaw_bias_deg) telemetry_model.yaw_bias_turn_on_rad = geo::deg2rad(*c.ahrs_yaw_bias_deg);
  TelemetrySynth telemetry(telemetry_model, derive_seed(c.seed, "telemetry"));

  SimSummary summary;
  std::vector<dataset::FrameRecord> frames;
  std::vector<dataset::TruthRecord> truth;
  const std::vector<int> jpeg_params{cv::IMWRITE_JPEG_QUALITY, sensor_params.jpeg_quality};
  const Eigen::Vector2d principal(camera.cx_px, camera.cy_px);
  const int n_frames = static_cast<int>(setup.frame_times_s.size());
  for (int i = 0; i < n_frames; ++i) {
    const double t = setup.frame_times_s[i];  // the frame's timestamp (telemetry and truth are at it)
    const Pose pose = traj.at(t);
    // The exposure: after the timestamp by the camera-IMU offset, with jitter (unknown sensors).
    double t_exp = t;
    if (c.unknown_sensors) {
      t_exp = std::clamp(t + unknown.time_offset_s + jitter_rng.normal(unknown.exposure_jitter_sigma_s), 0.0,
                         c.duration_s - 0.5 * sensor_params.exposure_s);
    }
    const Pose exposed = traj.at(t_exp);
    const CameraPose cam = camera_pose(true_camera, exposed.p_ned_m, camera_body(exposed));
    const bool blank = std::any_of(c.blank_spans_s.begin(), c.blank_spans_s.end(),
                                   [t](const auto& s) { return t >= s.first && t < s.second; });
    cv::Mat radiance;
    if (blank) {
      radiance = sensor.cloud_radiance(i);
      ++summary.blank_frames;
    } else {
      RenderedView view;
      try {
        view = renderer.render(cam);
      } catch (const SimError& e) {
        throw SimError(std::string(e.what()) + " at t = " + fmt(t, 1) + " s: the flight altitude is " +
                       fmt(c.ground_elevation_m + c.altitude_agl_m, 0) + " m, the terrain rises to " +
                       fmt(terrain_top_m, 0) + " m (raise --altitude-m or --ground-elevation-m)");
      }
      if (view.missing_fraction > 0.0) ++summary.frames_missing_imagery;
      radiance = view.radiance_bgr;
    }
    // Image motion of the scene centre during the exposure (translation and rotation).
    Eigen::Vector2d blur = Eigen::Vector2d::Zero();
    if (const auto g = ground_point(true_camera, cam, principal, 0.0)) {
      const double half = 0.5 * sensor_params.exposure_s;
      const Pose a = traj.at(t_exp - half), b = traj.at(t_exp + half);
      const auto pa = project(true_camera, camera_pose(true_camera, a.p_ned_m, camera_body(a)), *g);
      const auto pb = project(true_camera, camera_pose(true_camera, b.p_ned_m, camera_body(b)), *g);
      if (pa && pb) blur = *pb - *pa;
    }
    const cv::Mat image = sensor.expose(radiance, t, blur, i);
    const std::string name = frame_name(i);
    std::vector<uint8_t> jpeg;
    if (!cv::imencode(".jpg", image, jpeg, jpeg_params)) throw SimError("JPEG encoding failed for frame " + name);
    {
      std::ofstream f(c.out_dir / name, std::ios::binary);
      f.write(reinterpret_cast<const char*>(jpeg.data()), static_cast<std::streamsize>(jpeg.size()));
      if (!f) throw SimError("cannot write " + (c.out_dir / name).string() + " (disk full or no permission?)");
    }
    const geo::LatLonAlt lla = frame.from_ned(pose.p_ned_m);
    const AutopilotReport rep = telemetry.report(t, lla.alt_m, pose.q_body_to_ned);
    dataset::FrameRecord fr;
    fr.t_s = t;
    fr.image = name;
    fr.alt_m = rep.alt_m;
    fr.roll_deg = rep.roll_deg;
    fr.pitch_deg = rep.pitch_deg;
    fr.yaw_deg = rep.yaw_deg;
    frames.push_back(fr);
    const geo::EulerRad e = geo::euler_from_quat(pose.q_body_to_ned);
    dataset::TruthRecord tr;
    tr.t_s = t;
    tr.position = lla;
    tr.roll_deg = geo::rad2deg(e.roll);
    tr.pitch_deg = geo::rad2deg(e.pitch);
    tr.yaw_deg = geo::rad2deg(e.yaw);
    truth.push_back(tr);
    if (c.progress) c.progress(i + 1, n_frames);
  }
  dataset::write_frames_csv(c.out_dir / "frames.csv", frames);
  dataset::write_truth_csv(c.out_dir / "truth.csv", truth);

  // flight.yaml: the start as the autopilot's last GPS fix gives it.
  Rng fix_rng(derive_seed(c.seed, "initial-fix"));
  dataset::FlightInfo info;
  info.name = c.name;
  info.camera = camera;
  info.map = c.map_path;
  info.initial_fix_sigma_m = 5.0;
  const double axis_sigma = info.initial_fix_sigma_m / std::sqrt(2.0);  // RMS horizontal error = sigma
  const TruthState& s0 = traj.states().front();
  const Eigen::Vector3d fix_err(fix_rng.normal(axis_sigma), fix_rng.normal(axis_sigma), fix_rng.normal(3.0));
  info.initial_fix = frame.from_ned(s0.p_ned_m + fix_err);
  info.initial_v_ned_mps = s0.v_ned_mps + Eigen::Vector3d(fix_rng.normal(0.2), fix_rng.normal(0.2), fix_rng.normal(0.2));
  info.ground_elevation_m = c.ground_elevation_m;
  info.dem = c.estimator_dem_path;
  info.frame_rate_hz = c.frame_rate_hz;
  std::ostringstream notes;
  notes << "orthonav simulator; seed " << c.seed << "; camera sees " << render_path << " with season strength "
        << fmt(c.season_strength, 2) << "; route " << route_note << "; " << fmt(c.altitude_agl_m, 0) << " m AGL, airspeed "
        << fmt(setup.params.airspeed_command_mps, 1) << " m/s, wind " << fmt(c.wind_speed_mps, 1) << " m/s from "
        << fmt(c.wind_from_deg, 0) << " deg; IMU at " << fmt(c.imu_rate_hz, 0) << " Hz (MEMS model)";
  if (!c.blank_spans_s.empty()) {
    notes << "; cloud-covered frames in";
    for (const auto& [a, b] : c.blank_spans_s) notes << " [" << fmt(a, 1) << ", " << fmt(b, 1) << ") s";
  }
  if (!terrain.is_flat()) {
    notes << "; terrain: " << (c.terrain_dem_path.empty() ? "flat" : c.terrain_dem_path) << " + relief RMS "
          << fmt(c.relief_rms_m, 1) << " m (ground " << fmt(-terrain.max_down_m() + c.ground_elevation_m, 0) << " to "
          << fmt(terrain_top_m, 0) << " m)";
  }
  if (!misreg.none()) {
    notes << "; map misregistered against the world: a match lands (" << fmt(misreg.offset_ne_m.x(), 2) << ", "
          << fmt(misreg.offset_ne_m.y(), 2) << ") m N/E of the truth plus a smooth field of RMS "
          << fmt(c.misregistration_rms_m, 1) << " m per axis";
  }
  if (c.geometric_change > 0.0) {
    notes << "; geometric change " << fmt(c.geometric_change, 2) << ": " << change.moved.size() << " parcels moved, "
          << change.buildings_added << " buildings added, " << change.buildings_removed << " removed, "
          << change.trees_added << " trees grown, " << change.trees_cut << " cut, " << change.floods << " floods ("
          << fmt(100.0 * change.changed_fraction, 1) << " % of the imagery)";
  }
  if (!c.estimator_dem_path.empty()) notes << "; the estimator is given the DEM " << c.estimator_dem_path;
  if (c.unknown_sensors) notes << "; unknown sensors: " << unknown.describe();
  if (c.attitude_error_deg > 0.0 || c.ahrs_slow_tilt_deg > 0.0) notes << "; attitude errors: " << attitude_errors.describe();
  if (summary.frames_missing_imagery > 0) {
    notes << "; WARNING: " << summary.frames_missing_imagery << " frames show ground without imagery (rendered black)";
  }
  info.notes = notes.str();
  dataset::write_flight_yaml(c.out_dir / "flight.yaml", info);

  summary.frames = n_frames;
  summary.imu_samples = static_cast<int>(imu.size());
  summary.distance_km = traj.ground_distance_m() / 1000.0;
  summary.duration_s = c.duration_s;
  summary.out_dir = c.out_dir;
  summary.route_waypoints = static_cast<int>(route.size());
  summary.automatic_route = automatic;
  return summary;
}

}  // namespace orthonav::sim
