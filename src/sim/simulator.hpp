// The flight simulator behind `orthonav simulate`: flies a fixed-wing over a georeferenced map and
// writes a replay dataset whose camera sees the map changed by season and time, with MEMS-grade IMU
// and autopilot telemetry errors. The same configuration and seed give byte-identical files.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "sim/sim_error.hpp"

namespace orthonav::sim {

struct SimConfig {
  std::string map_path;             // --map: imagery the estimator will match against (written into flight.yaml as given)
  std::string render_from_path;     // --render-from: imagery the camera sees; empty = map_path
  uint64_t seed = 1;
  double duration_s = 180.0;
  double altitude_agl_m = 400.0;    // height above the (flat) ground
  double speed_mps = 25.0;          // airspeed, clamped to 15-35
  std::string route_file;           // empty = automatic route (format: sim/route.hpp)
  std::vector<std::pair<double, double>> blank_spans_s;  // [start,end) seconds of cloud-covered frames
  std::filesystem::path out_dir;
  double frame_rate_hz = 3.0;
  double imu_rate_hz = 200.0;
  double wind_speed_mps = 5.0, wind_from_deg = 250.0;
  double ground_elevation_m = 0.0;  // flat terrain height (ellipsoid); flight alt = this + altitude_agl_m
  double season_strength = 1.0;     // 0 = camera sees the map's pixels (photometric noise only), 1 = strong seasonal/temporal change
  // Content moved, built, demolished, grown, cut or flooded in the camera's world (sim/geometric_change.hpp):
  // 0 = none, 1 = a few years of farmland/suburb change, up to 3.
  double geometric_change = 0.0;
  // The autopilot's heading error (its yaw minus true yaw) at start; empty: drawn (2 deg sigma).
  std::optional<double> ahrs_yaw_bias_deg;
  // The world the camera sees (issue #11). terrain_dem_path: the ground follows this DEM (e.g. the
  // SRTM heights; where it has none, ground_elevation_m); relief_rms_m: a smooth synthetic relief on
  // top that no DEM knows (wavelengths 0.5-2x relief_wavelength_m). The flight keeps its altitude
  // ground_elevation_m + altitude_agl_m above the ellipsoid, so the height above ground varies.
  std::string terrain_dem_path;
  double relief_rms_m = 0.0;
  double relief_wavelength_m = 400.0;
  // The map misregistered against the world (truth stays the world's): a smooth field of this RMS per
  // axis (wavelengths 0.5-2x misregistration_wavelength_m) plus a global offset of map_offset_m in a
  // direction drawn from the seed.
  double misregistration_rms_m = 0.0;
  double misregistration_wavelength_m = 600.0;
  double map_offset_m = 0.0;
  // Sensors the estimator does not know (sim/unknown_sensors.hpp): IMU/AHRS/baro noise scaled, the
  // camera's focal length and distortion off its calibration, a camera-IMU time offset, exposure
  // jitter and a longer exposure, drawn from the seed; flight.yaml keeps the nominal camera.
  bool unknown_sensors = false;
  // The slow attitude errors of a real installation (sim/unknown_sensors.hpp AttitudeErrors), sigma in
  // degrees: the camera mounted off the IMU's axes and a slow AHRS roll/pitch error; 0 = none.
  double attitude_error_deg = 0.0;
  // The slow AHRS roll/pitch error's sigma on its own, deg (< 0: attitude_error_deg), to separate it
  // from the mount error.
  double ahrs_slow_tilt_deg = -1.0;
  // Written into flight.yaml as the DEM the estimator is given (empty: none, the estimator assumes
  // flat ground at ground_elevation_m).
  std::string estimator_dem_path;
  int image_width_px = 960, image_height_px = 720;
  double hfov_deg = 60.0;
  std::string name = "simulated flight";
  // Optional progress report (frames written, frames total); called from the simulating thread.
  std::function<void(int, int)> progress;
};

struct SimSummary {
  int frames = 0;
  int imu_samples = 0;
  double distance_km = 0.0;
  double duration_s = 0.0;
  std::filesystem::path out_dir;
  int blank_frames = 0;
  int frames_missing_imagery = 0;  // frames showing ground the render raster has no imagery for (0 on automatic routes)
  int route_waypoints = 0;
  bool automatic_route = true;
};

// Writes a replay dataset to config.out_dir (created if needed; frames/NNNNNN.jpg left from an
// earlier run there are removed). Throws SimError naming the bad option or file.
SimSummary simulate(const SimConfig& config);

}  // namespace orthonav::sim
