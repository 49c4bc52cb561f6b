// `orthonav run`: the live service. The flight-controller link and the camera are edges that feed
// one NavPipeline (the same filter, VO, matcher and re-localization that replay runs), owned by a
// single navigation thread; satellite matching runs on the pipeline's MatchWorker; the GPS_INPUT
// timer only reads the filter's output predictor. Altitudes are MSL throughout: the barometer is
// referenced to the start position's altitude, never to GLOBAL_POSITION_INT once we feed the autopilot.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <variant>

#include <nlohmann/json.hpp>

#include "camera/capture.hpp"
#include "estimation/sensor_datasheet.hpp"
#include "fc/fc_link.hpp"
#include "geo/geo.hpp"
#include "pipeline/nav_pipeline.hpp"
#include "service/lifecycle.hpp"
#include "service/state_file.hpp"
#include "service/systemd_notify.hpp"
#include "service/thermal.hpp"

namespace orthonav::maps {
class TiledMap;
class Dem;
}
namespace orthonav::api {
class HttpApi;
struct LocalizeRequest;
}

namespace orthonav::service {

struct InitPosition {
  double lat_deg = 0.0, lon_deg = 0.0, alt_msl_m = 0.0;
};

struct ServiceConfig {
  std::string fc_connection;           // see link/connection.hpp
  fc::FcConfig fc;
  std::optional<InitPosition> init;    // --init; otherwise the autopilot's GPS, else an operator hint
  double init_sigma_m = 10.0;          // 1-sigma of an --init position
  double min_fix_sigma_m = 2.0;        // never start better than this from the autopilot's GPS
  double status_every_s = 5.0;         // status JSON line on stdout; 0: only at exit
  double duration_s = 0.0;             // 0: until stopped
  bool imu_only = false;               // --estimator dr: the same filter on IMU, attitude and baro only
  std::string camera;                  // --camera SRC (camera/frame_source.hpp); "" none
  std::string camera_config;           // --camera-config FILE; "" = the simulator's camera
  std::optional<estimation::SensorDatasheet> sensors;  // --sensors FILE; none: the built-in datasheet
  std::string ai_camera_config;        // --ai-camera-config FILE: the gimballed AI camera's intrinsics (S6); "" none
  std::string map;                     // --map: imagery to match against (.mbtiles store or GDAL raster); "" none
  std::string plan;                    // --plan: flight plan whose corridor is preloaded; "" = the store's own
  double preload_buffer_m = 2000.0;    // M4: corridor half-width kept in RAM
  double preload_min_gsd_m = 1.0;      // finest window resolution served from RAM (maps::kDefaultPreloadFinestGsdM)
  size_t map_cache_mb = 256;           // decoded tiles beyond the preloaded corridor
  std::string dem;                     // --dem: terrain heights; "" flat ground_elevation_m
  double ground_elevation_m = 0.0;
  double max_input_age_s = 0.5;        // no IMU or measurement for this long: GPS_INPUT stops
  double frame_wait_s = 0.3;           // a frame waits at most this long for the IMU to reach it
  std::string record_dir;              // --record DIR: write a replay dataset of the run
  std::string state_file;              // --state-file: restart recovery (S3); "" off
  double state_max_age_s = 600.0;      // an older saved state is refused
  double failsafe_after_s = 10.0;      // S2: no valid estimate this long -> FAILSAFE
  double autopilot_dr_sigma_m = 300.0; // start from a dead-reckoning autopilot's position at this sigma; 0: never
  double debug_hang_nav_after_s = 0.0; // fault injection: the navigation thread stops working (watchdog checks)
  std::string api_bind = "127.0.0.1";  // S5: the local HTTP API; another address needs api_token
  int api_port = 8000;                 // -1: no API; 0: any free port
  std::string api_token;
  std::string thermal_source = "sysfs:/sys/class/thermal";  // S4: sysfs[:DIR], tegrastats[:CMD] or none
};

class Recorder;

// The corridor the flight preloads: --plan, else the store's own; an empty polyline when neither.
struct MissionCorridor {
  std::vector<geo::LatLon> polyline;
  double buffer_m = 0.0;
  std::string from;  // "plan FILE", "the store's corridor"
};
MissionCorridor mission_corridor(const ServiceConfig& cfg);
// The map of cfg.map with that corridor preloaded (throws for a missing or unreadable map).
std::shared_ptr<const maps::TiledMap> open_mission_map(const ServiceConfig& cfg);

class Service {
 public:
  // Throws std::invalid_argument / std::runtime_error for a bad connection, map, DEM or camera.
  explicit Service(ServiceConfig cfg);
  ~Service();
  void start();
  void stop();
  nlohmann::json status() const;

 private:
  using Input = std::variant<fc::ImuSample, fc::AttitudeSample, fc::AltitudeSample, fc::BaroSample, fc::AutopilotFix,
                             fc::ReLocalizationHint, fc::EkfStatusSample, ThermalReading>;
  void push(Input in);           // link reader thread
  void nav_loop();               // the navigation thread: owns pipeline_
  void handle(const Input& in);  // nav thread
  void on_imu(const fc::ImuSample& s);
  void on_attitude(const fc::AttitudeSample& s);
  void on_altitude(const fc::AltitudeSample& s);
  void on_baro(const fc::BaroSample& s);
  void on_fix(const fc::AutopilotFix& f);
  void on_hint(const fc::ReLocalizationHint& h);
  void on_thermal(const ThermalReading& r, double now);
  void try_frame(double now);
  void after_step(double now);
  // A start position waits for the IMU: a filter started before its first sample would publish an
  // estimate that goes stale (and GPS_INPUT that stops) before the IMU stream is up.
  struct StartPosition {
    double t_s = 0.0;
    InitPosition p;
    double sigma_m = 0.0;
    std::array<double, 3> v_ned{};
    std::string what;
    bool v_known = false;  // false: a fixed wing flying at an unknown velocity
  };
  void start_from(const StartPosition& s);
  // Restart recovery: the saved state's start position, dead-reckoned to now, when the autopilot
  // gave none (its GLOBAL_POSITION_INT is preferred: it dead-reckoned through our outage).
  void start_from_saved_state(double now);
  void update_lifecycle(double now, const estimation::eskf::GpsOutputSnapshot& out);
  void save_state_if_due(double now, const estimation::eskf::GpsOutputSnapshot& out);
  void initialize(const StartPosition& s);
  std::optional<double> altitude_msl(double t_s) const;
  void alert(uint8_t severity, const std::string& cause, const std::string& text, double now, double every_s = 10.0);
  double now_s() const;

  ServiceConfig cfg_;
  std::shared_ptr<const maps::TiledMap> map_;
  camera::CameraConfig camera_cfg_;
  std::unique_ptr<pipeline::NavPipeline> pipeline_;
  std::unique_ptr<fc::FcLink> fc_;
  camera::FrameQueue frames_{2};
  std::unique_ptr<camera::CaptureThread> capture_;
  std::unique_ptr<Recorder> recorder_;

  // Link reader -> nav thread.
  mutable std::mutex inbox_mutex_;
  std::condition_variable inbox_cv_;
  std::deque<Input> inbox_;
  std::atomic<uint64_t> inbox_dropped_{0};
  // Latest simulator pose (reader thread writes, capture thread reads).
  mutable std::mutex pose_mutex_;
  std::optional<camera::SimPose> sim_pose_;
  std::atomic<bool> sim_cloud_{false};

  std::atomic<bool> running_{false};
  std::thread nav_thread_;

  // Nav thread only.
  bool initialized_ = false;
  double last_imu_t_s_ = -1e300;
  std::optional<fc::AttitudeSample> last_att_;
  std::optional<fc::BaroSample> last_baro_;
  std::optional<fc::AltitudeSample> last_vfr_alt_, last_gpi_alt_;
  std::optional<double> baro_offset_m_;  // MSL altitude = pressure altitude + this
  std::optional<fc::EkfStatusSample> ekf_status_;
  std::optional<StartPosition> pending_start_;
  std::optional<fc::ReLocalizationHint> pending_hint_;
  std::optional<camera::CapturedFrame> pending_frame_;
  double waiting_said_t_s_ = -1e300;
  bool camera_lost_said_ = false;
  std::map<std::string, double> alert_t_s_;
  std::size_t attempts_seen_ = 0;
  double started_t_s_ = 0.0, last_record_t_s_ = -1e300, last_status_t_s_ = -1e300;

  SystemdNotifier sd_;
  // Thermal policy (S4): readings from the monitor thread, the policy on the nav thread.
  std::unique_ptr<ThermalMonitor> thermal_monitor_;
  ThermalPolicy thermal_;
  nlohmann::json thermal_status_ = nlohmann::json::object();  // under status_mutex_
  nlohmann::json thermal_transitions_ = nlohmann::json::array();
  // Object localization (S6) from the HTTP thread: the recent attitude and the heading offset (nav
  // thread writes), the terrain, the AI camera. A request may name the time its pixel was seen, up
  // to kLocalizeHistoryS back.
  static constexpr double kLocalizeHistoryS = 1.5;
  nlohmann::json localize(const api::LocalizeRequest& r);
  std::mutex att_mutex_;
  std::deque<pipeline::AttitudeSample> att_recent_;  // the autopilot's samples, kLocalizeHistoryS + 0.5 s
  double heading_offset_now_rad_ = 0.0, heading_offset_sigma_now_rad_ = 0.02;
  std::shared_ptr<const maps::Dem> dem_;
  std::optional<geo::CameraModel> ai_camera_;
  void start_api();
  std::unique_ptr<api::HttpApi> api_;
  std::string api_note_ = "off";
  double last_watchdog_t_s_ = -1e300;
  // Lifecycle (nav thread) and its gate on GPS_INPUT (read by the timer thread).
  Lifecycle life_;
  std::atomic<bool> gps_allowed_{false};
  nlohmann::json life_status_;  // under status_mutex_
  std::optional<SavedState> restart_;  // a saved state accepted at start-up
  double last_save_t_s_ = -1e300, last_life_status_t_s_ = -1e300, autopilot_alive_since_s_ = -1.0;
  std::string state_note_;  // what happened to the state file at start-up (status)
  std::thread state_writer_;
  std::mutex state_mutex_;
  std::condition_variable state_cv_;
  std::optional<SavedState> state_to_write_;
  std::atomic<uint64_t> state_writes_{0}, state_write_errors_{0};

  // Telemetry and status (written by the nav thread).
  std::atomic<float> gps_conf_{0.0f}, gps_drift_m_{0.0f}, sat_match_{0.0f};
  std::atomic<bool> initialized_flag_{false};
  mutable std::mutex status_mutex_;
  std::string init_source_;
  nlohmann::json nav_status_;
  struct Latency {
    std::deque<double> ms;
    void add(double v) {
      ms.push_back(v);
      if (ms.size() > 512) ms.pop_front();
    }
    nlohmann::json summary() const;
  };
  Latency vo_latency_, fix_latency_;
  std::atomic<uint64_t> frames_processed_{0}, frames_superseded_{0};
};

// Runs until `stop` becomes true (signal handler) or duration_s passes; prints status lines.
int run_service(const ServiceConfig& cfg, const std::atomic<bool>& stop);

}  // namespace orthonav::service
