#include "service/service.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <numbers>

#include "api/api.hpp"
#include "localize/object_localizer.hpp"
#include "geo/attitude.hpp"
#include "link/connection.hpp"
#include "maps/dem.hpp"
#include "maps/flight_plan.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tiled_map.hpp"
#include "mavlink/messages.hpp"
#include "service/gps_mapping.hpp"
#include "service/recorder.hpp"

namespace orthonav::service {

using namespace mavlink::enums;

namespace {
constexpr std::size_t kInboxCapacity = 4096;  // ~20 s of 200 Hz telemetry: only a stalled nav thread fills it
constexpr double kWaitingEveryS = 10.0;
constexpr double kCameraLostAfterS = 2.0;
constexpr double kEkfStatusFreshS = 3.0;
constexpr double kDeg = 180.0 / std::numbers::pi;  // rad -> deg for the status JSON

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::round(q * static_cast<double>(v.size() - 1)))];
}
}  // namespace

nlohmann::json Service::Latency::summary() const {
  std::vector<double> v(ms.begin(), ms.end());
  return {{"n", v.size()}, {"p50_ms", percentile(v, 0.5)}, {"p99_ms", percentile(v, 0.99)},
          {"max_ms", v.empty() ? 0.0 : *std::max_element(v.begin(), v.end())}};
}

double Service::now_s() const { return fc::to_t_s(std::chrono::steady_clock::now()); }

MissionCorridor mission_corridor(const ServiceConfig& cfg) {
  MissionCorridor c;
  c.buffer_m = cfg.preload_buffer_m;
  if (!cfg.plan.empty()) {
    c.polyline = maps::read_flight_plan(cfg.plan).waypoints;
    c.from = "plan " + cfg.plan;
  } else if (cfg.map.ends_with(".mbtiles")) {
    if (const auto sc = maps::MbtilesStore(cfg.map, maps::MbtilesStore::Mode::kReadOnly).corridor()) {
      c.polyline = sc->polyline;
      c.buffer_m = std::min(c.buffer_m, sc->buffer_m);
      c.from = "the store's corridor";
    }
  }
  return c;
}

// M4: the map is tiled with bounded memory; the flight's corridor is read into RAM before the
// flight, so matching does no disk I/O while flying it.
std::shared_ptr<const maps::TiledMap> open_mission_map(const ServiceConfig& cfg) {
  maps::TiledMapOptions o;
  o.cache_budget_bytes = cfg.map_cache_mb << 20;
  auto map = maps::open_tiled_map(cfg.map, o);
  if (const auto ce90 = map->stated_accuracy_ce90_m())
    spdlog::info("service: map {}: stated accuracy CE90 {:.1f} m (reference sigma {:.2f} m per axis)", map->description(), *ce90,
                 maps::ce90_to_sigma_per_axis_m(*ce90));
  else
    spdlog::info("service: map {} states no accuracy: reference sigma {:.2f} m per axis (the default)", map->description(),
                 pipeline::PipelineConfig{}.map_reference_sigma_m);
  const MissionCorridor corridor = mission_corridor(cfg);
  if (corridor.polyline.empty()) {
    spdlog::warn("service: map {}: no flight plan (--plan) and no corridor in the store: tiles load from disk in flight",
                 map->description());
    return map;
  }
  const auto t0 = std::chrono::steady_clock::now();
  const size_t n = map->preload_corridor(corridor.polyline, corridor.buffer_m, cfg.preload_min_gsd_m);
  const auto st = map->stats();
  spdlog::info("service: map {}: corridor +/- {:.0f} m preloaded, {} tiles, {:.1f} MB in {:.1f} s", map->description(),
               corridor.buffer_m, n, static_cast<double>(st.preloaded_bytes) / 1e6,
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return map;
}

Service::Service(ServiceConfig cfg) : cfg_(std::move(cfg)) {
  auto transport = link::make_transport(link::parse_connection(cfg_.fc_connection));
  camera_cfg_ = cfg_.camera_config.empty() ? camera::default_camera_config() : camera::load_camera_config(cfg_.camera_config);
  if (!cfg_.ai_camera_config.empty()) ai_camera_ = camera::load_camera_config(cfg_.ai_camera_config).model;

  pipeline::PipelineConfig pc;
  pc.camera = camera_cfg_.model;
  pc.ground_elevation_m = cfg_.ground_elevation_m;
  pc.async_matching = true;
  if (cfg_.sensors) estimation::apply(*cfg_.sensors, pc.eskf);
  pc.eskf.output.max_input_age_s = cfg_.max_input_age_s;
  pc.eskf.history_s = 3.0;  // a fix may take this long from exposure to the filter (queue + match)
  if (!cfg_.imu_only && !cfg_.dem.empty()) {
    pc.dem = std::make_shared<maps::Dem>(maps::Dem::open(cfg_.dem));
    dem_ = pc.dem;
    spdlog::info("service: terrain {}", pc.dem->description());
  }
  if (!cfg_.imu_only && !cfg_.map.empty()) {
    map_ = open_mission_map(cfg_);
  }
  pipeline_ = std::make_unique<pipeline::NavPipeline>(pc, map_);
  if (cfg_.thermal_source != "none")
    thermal_monitor_ = std::make_unique<ThermalMonitor>(cfg_.thermal_source, [this](const ThermalReading& r) { push(r); });
  if (!cfg_.record_dir.empty())
    recorder_ = std::make_unique<Recorder>(cfg_.record_dir, camera_cfg_.model, cfg_.map, cfg_.dem, cfg_.ground_elevation_m);

  const bool render = cfg_.camera.starts_with("render:");
  if (render) {
    const auto extra = fc::simulator_stream_wants();
    cfg_.fc.streams.insert(cfg_.fc.streams.end(), extra.begin(), extra.end());
  }
  fc::FcCallbacks cb;
  cb.ingest.on_imu = [this](const fc::ImuSample& s) { push(s); };
  cb.ingest.on_attitude = [this](const fc::AttitudeSample& s) { push(s); };
  cb.ingest.on_altitude = [this](const fc::AltitudeSample& s) { push(s); };
  cb.ingest.on_baro = [this](const fc::BaroSample& s) { push(s); };
  cb.ingest.on_fix = [this](const fc::AutopilotFix& f) { push(f); };
  cb.ingest.on_ekf_status = [this](const fc::EkfStatusSample& s) { push(s); };
  cb.on_hint = [this](const fc::ReLocalizationHint& h) { push(h); };
  cb.ingest.on_sim_pose = [this](const fc::SimPoseSample& p) {
    camera::SimPose sp;
    sp.t_s = p.t_s;
    sp.lat_deg = p.lat_deg;
    sp.lon_deg = p.lon_deg;
    sp.has_alt = p.has_alt;
    sp.alt_msl_m = p.alt_msl_m;
    sp.roll_rad = p.roll_rad;
    sp.pitch_rad = p.pitch_rad;
    sp.yaw_rad = p.yaw_rad;
    sp.has_velocity = p.has_velocity;
    sp.v_ned_mps = p.v_ned_mps;
    sp.has_body_rate = p.has_body_rate;
    sp.body_rate_radps = p.body_rate_radps;
    sp.in_cloud = sim_cloud_.load();
    {
      std::lock_guard lock(pose_mutex_);
      if (!sp.has_alt && sim_pose_ && sim_pose_->has_alt) {  // SIMSTATE: keep SIM_STATE's altitude
        sp.has_alt = true;
        sp.alt_msl_m = sim_pose_->alt_msl_m;
      }
      sim_pose_ = sp;
    }
    if (recorder_ && sp.has_alt) {
      dataset::TruthRecord t;
      t.t_s = sp.t_s;
      t.position = {sp.lat_deg, sp.lon_deg, sp.alt_msl_m};
      t.roll_deg = geo::rad2deg(sp.roll_rad);
      t.pitch_deg = geo::rad2deg(sp.pitch_rad);
      t.yaw_deg = geo::rad2deg(sp.yaw_rad);
      recorder_->truth(t);
    }
  };
  cb.ingest.on_named_value = [this](const std::string& name, float value, double) {
    if (name == "sim_cloud") sim_cloud_.store(value > 0.5f);
  };
  // The timer thread: a lock-free read of the filter's output predictor, nothing else.
  auto provider = [this](const fc::TimeSample& now) -> std::optional<fc::GpsOutput> {
    if (!gps_allowed_.load(std::memory_order_acquire)) return std::nullopt;  // FAILSAFE or not yet RUNNING
    return to_gps_output(pipeline_->gps_output(fc::to_t_s(now.mono)), false);
  };
  auto telemetry = [this] {
    fc::TelemetryValues v;
    v.gps_conf = gps_conf_.load();
    v.gps_drift_m = gps_drift_m_.load();
    v.sat_match = sat_match_.load();
    return v;
  };
  fc_ = std::make_unique<fc::FcLink>(cfg_.fc, std::move(transport), std::move(cb), provider, telemetry);
  life_ = Lifecycle(LifeConfig{cfg_.failsafe_after_s, 3.0});
  life_status_ = {{"state", to_string(life_.state())}, {"reason", life_.reason()}, {"since_s", 0.0},
                  {"gps_input_allowed", false}, {"transitions", nlohmann::json::array()}};
  if (!cfg_.state_file.empty()) {
    const auto loaded = load_state(cfg_.state_file, unix_now_s(), cfg_.state_max_age_s);
    if (const auto* saved = std::get_if<SavedState>(&loaded)) {
      restart_ = *saved;
      char b[160];
      std::snprintf(b, sizeof b, "restart: saved state from %.0f s ago at %.6f, %.6f (sigma %.0f m)",
                    unix_now_s() - saved->wall_time_unix_s, saved->position.lat_deg, saved->position.lon_deg, saved->sigma_h_m);
      state_note_ = b;
      spdlog::warn("service: {}", state_note_);
    } else {
      state_note_ = "state file not used: " + std::get<StateRefused>(loaded).reason;
      if (std::filesystem::exists(cfg_.state_file)) spdlog::warn("service: {} ({})", state_note_, cfg_.state_file);
      else spdlog::info("service: {}", state_note_);
    }
  }

  if (!cfg_.camera.empty() && !cfg_.imu_only) {
    camera::SourceOptions so;
    so.config = camera_cfg_;
    so.clock = [this] { return now_s(); };
    so.ground_elevation_m = cfg_.ground_elevation_m;
    so.pose = [this]() -> std::optional<camera::SimPose> {
      std::lock_guard lock(pose_mutex_);
      auto p = sim_pose_;
      if (p) p->in_cloud = sim_cloud_.load();
      return p;
    };
    capture_ = std::make_unique<camera::CaptureThread>(camera::make_frame_source(cfg_.camera, so), camera_cfg_,
                                                       so.clock, frames_);
  }
  start_api();
}

nlohmann::json Service::localize(const api::LocalizeRequest& r) {
  const double now = now_s();
  const double unix_now = unix_now_s();
  // The pose when the pixel was seen: the detector's frame is older than its request.
  const auto age = localize::request_age(r.t_unix_s, unix_now, kLocalizeHistoryS);
  if (!age.error.empty()) throw std::invalid_argument(age.error);
  const double age_s = age.age_s;
  const double t = now - age_s;
  const auto out = pipeline_->gps_output(t);  // the seqlocked predictor: safe from any thread
  if (!initialized_flag_.load() || !out.valid) throw std::invalid_argument("no valid position estimate now");
  std::optional<pipeline::AttitudeSample> sample;
  double off = 0.0, off_sigma = 0.02;
  {
    std::lock_guard lock(att_mutex_);
    sample = pipeline::attitude_at(att_recent_, t);
    off = heading_offset_now_rad_;
    off_sigma = heading_offset_sigma_now_rad_;
  }
  if (!sample || std::abs(t - sample->att.t_s) > 1.0) throw std::invalid_argument("no recent attitude from the autopilot");
  const estimation::AttitudeInput& att = sample->att;
  geo::CameraModel cam = camera_cfg_.model;
  if (r.camera == "ai") {
    if (!ai_camera_) throw std::invalid_argument("no AI camera configured (give --ai-camera-config)");
    cam = localize::gimballed_camera(*ai_camera_, {r.pan_deg, r.tilt_deg, r.zoom});
  }
  localize::AircraftState a;
  a.position = out.position;
  const double s2 = 0.5 * out.sigma_h_m * out.sigma_h_m;  // DRMS -> per axis
  a.cov_ned_m2 = Eigen::Vector3d(s2, s2, 9.0).asDiagonal();
  a.attitude = {att.roll_rad, att.pitch_rad, att.yaw_rad - off};
  const double rp = geo::deg2rad(0.5);  // the autopilot's roll/pitch (AHRS datasheet class)
  a.cov_attitude_rad2 = Eigen::Vector3d(rp * rp, rp * rp, std::max(off_sigma, geo::deg2rad(0.5)) * std::max(off_sigma, geo::deg2rad(0.5))).asDiagonal();
  localize::TerrainFn terrain;
  if (dem_) terrain = [dem = dem_](const geo::LatLon& p) { return dem->elevation_m(p); };
  const auto g = localize::localize_pixel(cam, {r.u_px, r.v_px}, a, terrain, cfg_.ground_elevation_m);
  if (!g.ok) throw std::invalid_argument(g.why);
  return {{"lat_deg", g.position.lat_deg},
          {"lon_deg", g.position.lon_deg},
          {"alt_m", g.position.alt_m},
          {"sigma_h_m", g.sigma_h_m},
          {"cov_ne_m2", {{g.cov_ne_m2(0, 0), g.cov_ne_m2(0, 1)}, {g.cov_ne_m2(1, 0), g.cov_ne_m2(1, 1)}}},
          {"slant_range_m", g.slant_range_m},
          {"terrain", g.terrain_from_dem ? "dem" : "flat"},
          {"aircraft_sigma_h_m", out.sigma_h_m},
          {"t_unix_s", unix_now - age_s},  // when: the pose used is the one at the request's time
          {"camera", r.camera}};
}

void Service::start_api() {
  if (cfg_.api_port < 0) return;
  api::ApiConfig ac;
  ac.bind = cfg_.api_bind;
  ac.port = cfg_.api_port;
  ac.token = cfg_.api_token;
  api::ApiHandlers handlers;
  handlers.status = [this] { return status(); };
  handlers.localize = [this](const api::LocalizeRequest& r) { return localize(r); };
  handlers.hint = [this](const api::HintRequest& r) {
    fc::ReLocalizationHint h;
    h.lat_deg = r.lat_deg;
    h.lon_deg = r.lon_deg;
    h.sigma_m = r.sigma_m;
    h.t_s = now_s();
    spdlog::info("service: hint from the HTTP API: {:.6f}, {:.6f} (sigma {:.0f} m)", r.lat_deg, r.lon_deg, r.sigma_m);
    push(h);
    return true;
  };
  try {
    api_ = std::make_unique<api::HttpApi>(ac, handlers);
    api_note_ = "listening on " + ac.bind + ":" + std::to_string(api_->port());
    spdlog::info("service: HTTP API {}", api_note_);
  } catch (const std::runtime_error& e) {
    // The API serves the AI computer and the crew; navigation goes on without it.
    api_note_ = e.what();
    spdlog::error("service: {}", api_note_);
  }
}

Service::~Service() {
  api_.reset();  // no request may reach a half-destroyed service
  stop();
}

void Service::start() {
  if (running_.exchange(true)) return;
  started_t_s_ = now_s();
  nav_thread_ = std::thread([this] { nav_loop(); });
  if (!cfg_.state_file.empty()) {
    // fsync can take tens of milliseconds on flash: never on the navigation thread.
    state_writer_ = std::thread([this] {
      std::unique_lock lock(state_mutex_);
      while (running_.load()) {
        state_cv_.wait(lock, [this] { return state_to_write_.has_value() || !running_.load(); });
        if (!state_to_write_) continue;
        const SavedState st = *state_to_write_;
        state_to_write_.reset();
        lock.unlock();
        try {
          save_state(cfg_.state_file, st);
          state_writes_.fetch_add(1);
        } catch (const std::exception& e) {
          if (state_write_errors_.fetch_add(1) % 60 == 0) spdlog::error("service: {}", e.what());
        }
        lock.lock();
      }
    });
  }
  if (restart_) {
    fc_->post_statustext(MAV_SEVERITY_WARNING, "orthonav: restarted in flight, resuming from saved state");
  } else if (!state_note_.empty() && std::filesystem::exists(cfg_.state_file)) {
    fc_->post_statustext(MAV_SEVERITY_WARNING, "orthonav: saved state refused, starting fresh");
  }
  if (cfg_.init) {
    fc::AutopilotFix f;  // handled on the nav thread like any start position
    f.t_s = now_s();
    f.lat_deg = cfg_.init->lat_deg;
    f.lon_deg = cfg_.init->lon_deg;
    f.alt_msl_m = cfg_.init->alt_msl_m;
    f.msgid = 0;  // 0: --init
    push(f);
  }
  fc_->start();
  if (capture_) capture_->start();
  if (thermal_monitor_) thermal_monitor_->start();
  // Map preloaded, link and camera opened, threads running: systemd may consider us started.
  sd_.ready();
  if (sd_.active())
    spdlog::info("service: systemd notified (watchdog {})",
                 sd_.watchdog_interval_s() > 0 ? std::to_string(sd_.watchdog_interval_s()) + " s" : "off");
}

void Service::stop() {
  if (!running_.exchange(false)) return;
  sd_.stopping();
  if (thermal_monitor_) thermal_monitor_->stop();
  if (capture_) capture_->stop();
  if (fc_) fc_->stop();
  inbox_cv_.notify_all();
  if (nav_thread_.joinable()) nav_thread_.join();
  {
    std::lock_guard lock(state_mutex_);  // the writer is now waiting or sees running_ false: no lost wake-up
  }
  state_cv_.notify_all();
  if (state_writer_.joinable()) state_writer_.join();
  if (recorder_) recorder_->finish();
}

void Service::push(Input in) {
  {
    std::lock_guard lock(inbox_mutex_);
    if (inbox_.size() >= kInboxCapacity) {
      inbox_.pop_front();
      inbox_dropped_.fetch_add(1);
    }
    inbox_.push_back(std::move(in));
  }
  inbox_cv_.notify_one();
}

void Service::nav_loop() {
  std::deque<Input> batch;
  while (running_.load()) {
    {
      std::unique_lock lock(inbox_mutex_);
      inbox_cv_.wait_for(lock, std::chrono::milliseconds(10), [this] { return !inbox_.empty() || !running_.load(); });
      batch.swap(inbox_);
    }
    const double now = now_s();
    if (cfg_.debug_hang_nav_after_s > 0 && now - started_t_s_ > cfg_.debug_hang_nav_after_s) {
      // Fault injection: the navigation thread stops working (and stops feeding the watchdog).
      batch.clear();
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      continue;
    }
    // The watchdog is fed from here only, so it starves when navigation hangs.
    if (sd_.watchdog_interval_s() > 0 && now - last_watchdog_t_s_ >= sd_.watchdog_interval_s() / 3) {
      last_watchdog_t_s_ = now;
      sd_.watchdog();
    }
    for (const Input& in : batch) handle(in);
    batch.clear();
    try_frame(now);
    after_step(now);
  }
}

void Service::handle(const Input& in) {
  std::visit(
      [this](const auto& v) {
        using T = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<T, fc::ImuSample>) on_imu(v);
        else if constexpr (std::is_same_v<T, fc::AttitudeSample>) on_attitude(v);
        else if constexpr (std::is_same_v<T, fc::AltitudeSample>) on_altitude(v);
        else if constexpr (std::is_same_v<T, fc::BaroSample>) on_baro(v);
        else if constexpr (std::is_same_v<T, fc::AutopilotFix>) on_fix(v);
        else if constexpr (std::is_same_v<T, fc::ReLocalizationHint>) on_hint(v);
        else if constexpr (std::is_same_v<T, fc::EkfStatusSample>) ekf_status_ = v;
        else if constexpr (std::is_same_v<T, ThermalReading>) on_thermal(v, now_s());
      },
      in);
}

void Service::on_thermal(const ThermalReading& r, double now) {
  const auto hottest = r.hottest();
  const auto t = thermal_.update(now, hottest ? std::optional<double>(hottest->temp_c) : std::nullopt);
  if (t) {
    pipeline_->set_thermal(t->to);
    const bool hotter = t->to > t->from;
    static constexpr const char* kWhat[] = {"full pipeline", "matching every 5-10 frames", "matching every 10-15 frames",
                                            "VO + IMU only, confidence LOW"};
    const std::string text = fmt::format("orthonav: thermal {} ({:.0f} C {}): {}", to_string(t->to), t->temp_c,
                                         hottest ? hottest->name : "?", kWhat[static_cast<int>(t->to)]);
    if (hotter) spdlog::warn("service: {}", text);
    else spdlog::info("service: {}", text);
    fc_->post_statustext(t->to == ThermalLevel::kCritical ? MAV_SEVERITY_CRITICAL
                         : hotter                        ? MAV_SEVERITY_WARNING
                                                         : MAV_SEVERITY_INFO,
                         text);
  }
  std::lock_guard lock(status_mutex_);
  if (t) {
    thermal_transitions_.push_back({{"t_s", now - started_t_s_}, {"from", to_string(t->from)}, {"to", to_string(t->to)},
                                    {"temp_c", t->temp_c}});
    if (thermal_transitions_.size() > 64) thermal_transitions_.erase(thermal_transitions_.begin());
  }
  nlohmann::json zones = nlohmann::json::object();
  for (const auto& z : r.zones) zones[z.name] = z.temp_c;
  thermal_status_ = {{"level", to_string(thermal_.level())},
                     {"hottest_c", hottest ? nlohmann::json(hottest->temp_c) : nlohmann::json()},
                     {"zones", zones},
                     {"rejected_zones", r.rejected},
                     {"transitions", thermal_transitions_}};
}

void Service::on_imu(const fc::ImuSample& s) {
  last_imu_t_s_ = s.t_s;
  if (!initialized_ && pending_start_) {
    StartPosition sp = *pending_start_;
    pending_start_.reset();
    sp.t_s = s.t_s;
    initialize(sp);
    if (pending_hint_) {
      const auto h = *pending_hint_;
      pending_hint_.reset();
      on_hint(h);
    }
  }
  if (!initialized_) return;
  estimation::ImuInput in;
  in.t_s = s.t_s;
  in.gyro_radps = Eigen::Vector3d(s.gyro_radps[0], s.gyro_radps[1], s.gyro_radps[2]);
  in.accel_mps2 = Eigen::Vector3d(s.accel_mps2[0], s.accel_mps2[1], s.accel_mps2[2]);
  pipeline_->on_imu(in);
  if (recorder_) recorder_->imu({in.t_s, in.gyro_radps, in.accel_mps2});
}

void Service::on_attitude(const fc::AttitudeSample& s) {
  last_att_ = s;
  {
    std::lock_guard lock(att_mutex_);
    att_recent_.push_back({{s.t_s, s.roll_rad, s.pitch_rad, s.yaw_rad}, std::nullopt});
    // By time, and by count in case the stamps stop advancing (a clamped clock): 2 s at 200 Hz.
    while (att_recent_.size() > 400 || (att_recent_.size() > 2 && att_recent_.front().att.t_s < s.t_s - kLocalizeHistoryS - 0.5))
      att_recent_.pop_front();
    if (initialized_) {
      heading_offset_now_rad_ = pipeline_->heading_offset_rad();
      heading_offset_sigma_now_rad_ = pipeline_->heading_offset_sigma_rad();
    }
  }
  if (initialized_) pipeline_->on_attitude({s.t_s, s.roll_rad, s.pitch_rad, s.yaw_rad});
}

std::optional<double> Service::altitude_msl(double t_s) const {
  // The barometer, referenced at start; the autopilot's VFR_HUD altitude when there is no barometer stream.
  if (last_baro_ && baro_offset_m_ && t_s - last_baro_->t_s < 1.0) return last_baro_->pressure_alt_m + *baro_offset_m_;
  if (last_vfr_alt_ && t_s - last_vfr_alt_->t_s < 2.0) return last_vfr_alt_->alt_msl_m;
  return std::nullopt;
}

void Service::on_baro(const fc::BaroSample& s) {
  last_baro_ = s;
  if (!initialized_) return;
  if (!baro_offset_m_) {
    // The barometer came up after the start position: reference it to the filter's altitude now
    // (the start altitude carried by the baro-less filter for the moment since).
    baro_offset_m_ = pipeline_->estimate_at(s.t_s).position.alt_m - s.pressure_alt_m;
    spdlog::info("service: barometer referenced: MSL = pressure altitude {:+.1f} m", *baro_offset_m_);
  }
  pipeline_->on_altitude({s.t_s, s.pressure_alt_m + *baro_offset_m_});
}

void Service::on_altitude(const fc::AltitudeSample& s) {
  // GLOBAL_POSITION_INT's altitude is the autopilot's fused solution: once our GPS_INPUT reaches it,
  // it partly echoes our own output, so it is only a start-up reference.
  if (s.msgid == mavlink::GlobalPositionInt::kId) {
    last_gpi_alt_ = s;
    return;
  }
  last_vfr_alt_ = s;
  if (initialized_ && !(last_baro_ && baro_offset_m_ && s.t_s - last_baro_->t_s < 1.0))
    pipeline_->on_altitude({s.t_s, s.alt_msl_m});
  if (pending_hint_) {
    const auto h = *pending_hint_;
    pending_hint_.reset();
    on_hint(h);
  }
}

void Service::initialize(const StartPosition& s) {
  const InitPosition& p = s.p;
  const double sigma_m = s.sigma_m;
  const std::string& what = s.what;
  estimation::InitialFix fix;
  fix.t_s = std::max(s.t_s, last_imu_t_s_);
  fix.position = {p.lat_deg, p.lon_deg, p.alt_msl_m};
  fix.sigma_h_m = sigma_m;
  fix.v_ned_mps = Eigen::Vector3d(s.v_ned[0], s.v_ned[1], s.v_ned[2]);
  fix.sigma_v_mps = s.v_known ? 1.0 : 15.0;  // unknown: a fixed wing flies at ~25 m/s in some direction
  const bool restarting = restart_ && what.rfind("restart", 0) == 0;
  if (restarting) {
    fix.accel_bias_mps2 = restart_->accel_bias_mps2;
    fix.gyro_bias_radps = restart_->gyro_bias_radps;
    fix.ahrs_yaw_bias_rad = restart_->heading_offset_rad;
    fix.ahrs_yaw_bias_sigma_rad = std::max(restart_->heading_offset_sigma_rad, 0.01);
    fix.vo_scale = restart_->vo_scale;
    fix.vo_scale_sigma = std::max(restart_->vo_scale_sigma, 0.002);
    if (restart_->camera_tilt_sigma_rad > 0.0) {
      fix.camera_tilt_rad = restart_->camera_tilt_rad;
      fix.camera_tilt_sigma_rad = std::max(restart_->camera_tilt_sigma_rad, 0.0009);  // 0.05 deg
    }
    // The camera pipeline restarts with the companion (its queueing may settle differently): 5 ms at least.
    if (restart_->camera_time_offset_sigma_s > 0.0) {
      fix.camera_time_offset_s = restart_->camera_time_offset_s;
      fix.camera_time_offset_sigma_s = std::max(restart_->camera_time_offset_sigma_s, 0.005);
    }
  }
  pipeline_->initialize(fix);
  if (last_att_) pipeline_->on_attitude({last_att_->t_s, last_att_->roll_rad, last_att_->pitch_rad, last_att_->yaw_rad});
  if (last_baro_) baro_offset_m_ = p.alt_msl_m - last_baro_->pressure_alt_m;
  if (const auto alt = altitude_msl(fix.t_s)) pipeline_->on_altitude({fix.t_s, *alt});
  initialized_ = true;
  initialized_flag_.store(true);
  if (recorder_) recorder_->started(fix.position, sigma_m, fix.v_ned_mps);
  {
    std::lock_guard lock(status_mutex_);
    init_source_ = what;
  }
  spdlog::info("service: estimator initialised from {} at {:.7f}, {:.7f}, {:.1f} m MSL (sigma {:.0f} m)", what,
               p.lat_deg, p.lon_deg, p.alt_msl_m, sigma_m);
  fc_->post_statustext(MAV_SEVERITY_INFO, "orthonav: position initialised from " + what);
}

void Service::start_from(const StartPosition& s) {
  constexpr double kImuFreshS = 0.2;
  if (s.t_s - last_imu_t_s_ <= kImuFreshS) {
    initialize(s);
    return;
  }
  // A better source replaces a pending one of lower rank only if none is pending (first come).
  if (!pending_start_) spdlog::info("service: start position from {} waits for the IMU stream", s.what);
  if (!pending_start_ || s.what != "--init") pending_start_ = s;
}

void Service::on_fix(const fc::AutopilotFix& f) {
  if (initialized_) return;  // start-up only: once we feed GPS_INPUT, the autopilot's position is partly ours
  if (f.msgid == 0) {
    start_from({f.t_s, {f.lat_deg, f.lon_deg, f.alt_msl_m}, cfg_.init_sigma_m, {0, 0, 0}, "--init"});
    return;
  }
  if (pending_start_ && pending_start_->what == "--init") return;  // the operator's choice stands
  if (f.msgid == mavlink::GpsRawInt::kId) {
    // A real receiver's 3D fix (ingest drops fix_type < 3 and zero positions); never better than it says.
    const double sigma = std::max(f.sigma_h_m > 0 ? f.sigma_h_m : 5.0, cfg_.min_fix_sigma_m);
    start_from({f.t_s, {f.lat_deg, f.lon_deg, f.alt_msl_m}, sigma, f.v_ned_mps, "autopilot GPS_RAW_INT", f.has_velocity});
    return;
  }
  if (f.msgid == mavlink::GlobalPositionInt::kId && restart_) {
    // After our restart the autopilot has dead-reckoned from our last GPS_INPUT: its position is
    // the best there is now, if it agrees with where the saved state says we could be.
    const double age = std::max(0.0, unix_now_s() - restart_->wall_time_unix_s);
    const Eigen::Vector2d v_ne = restart_->v_ned_mps.head<2>();
    const geo::LatLon dr = geo::destination({restart_->position.lat_deg, restart_->position.lon_deg},
                                            geo::rad2deg(std::atan2(v_ne.y(), v_ne.x())), v_ne.norm() * age);
    const double off_m = geo::distance_m(dr, {f.lat_deg, f.lon_deg});
    if (off_m > 200.0 + v_ne.norm() * age) {
      if (now_s() - waiting_said_t_s_ >= kWaitingEveryS)
        spdlog::warn("service: autopilot position {:.0f} m from the saved state's: not used", off_m);
      return;
    }
    const double sigma = std::max(restart_->sigma_h_m, cfg_.min_fix_sigma_m) + 3.0 * age;
    start_from({f.t_s, {f.lat_deg, f.lon_deg, f.alt_msl_m}, sigma, f.v_ned_mps,
                "restart: saved state + autopilot GLOBAL_POSITION_INT", f.has_velocity});
    return;
  }
  // GLOBAL_POSITION_INT: once the autopilot's EKF says its horizontal position is absolute (before
  // it has an origin it reports 0, 0 or a constant-position placeholder) at the start-up sigma;
  // when it says it is dead-reckoning (it had an origin, then lost GPS: we started late or came
  // back without a saved state) at a dead-reckoning sigma the matcher's search then narrows.
  if (!ekf_status_ || f.t_s - ekf_status_->t_s > kEkfStatusFreshS) return;
  if (ekf_status_->horiz_abs()) {
    start_from({f.t_s, {f.lat_deg, f.lon_deg, f.alt_msl_m}, std::max(cfg_.init_sigma_m, cfg_.min_fix_sigma_m), f.v_ned_mps,
                "autopilot GLOBAL_POSITION_INT", f.has_velocity});
  } else if (cfg_.autopilot_dr_sigma_m > 0 && std::abs(f.lat_deg) > 1e-5 && std::abs(f.lon_deg) > 1e-5) {
    start_from({f.t_s, {f.lat_deg, f.lon_deg, f.alt_msl_m}, cfg_.autopilot_dr_sigma_m, f.v_ned_mps,
                "autopilot GLOBAL_POSITION_INT (dead reckoning)", f.has_velocity});
  }
}

void Service::on_hint(const fc::ReLocalizationHint& h) {
  if (!initialized_) {
    // A hint is a start position too (E5 MANUAL); its altitude is the autopilot's.
    std::optional<double> alt = altitude_msl(h.t_s);
    if (!alt && last_gpi_alt_) alt = last_gpi_alt_->alt_msl_m;
    if (!alt) {
      spdlog::warn("service: hint kept until the autopilot reports an altitude (VFR_HUD)");
      pending_hint_ = h;
      return;
    }
    start_from({h.t_s, {h.lat_deg, h.lon_deg, *alt}, h.sigma_m, {0, 0, 0}, "operator hint"});
    if (!initialized_) {
      pending_hint_ = h;  // searched around once the filter starts
      return;
    }
  }
  if (pipeline_->on_hint(std::max(h.t_s, last_imu_t_s_), {h.lat_deg, h.lon_deg}, h.sigma_m))
    spdlog::info("service: operator hint {:.6f}, {:.6f}: searching around it", h.lat_deg, h.lon_deg);
}

void Service::try_frame(double now) {
  if (auto f = frames_.try_pop()) {
    if (pending_frame_) frames_superseded_.fetch_add(1);
    pending_frame_ = std::move(f);
  }
  if (!pending_frame_) return;
  if (!initialized_) {
    pending_frame_.reset();
    return;
  }
  // The filter clones its state at the exposure: wait (briefly) until the IMU has reached it.
  if (last_imu_t_s_ < pending_frame_->t_s && now - pending_frame_->t_s < cfg_.frame_wait_s) return;
  camera::CapturedFrame f = std::move(*pending_frame_);
  pending_frame_.reset();
  pipeline_->on_frame({f.t_s, f.image});
  frames_processed_.fetch_add(1);
  const double done = now_s();
  {
    std::lock_guard lock(status_mutex_);
    vo_latency_.add(1e3 * (done - f.t_s));
  }
  if (recorder_) {
    dataset::FrameRecord r;
    r.t_s = f.t_s;
    if (const auto alt = altitude_msl(f.t_s)) r.alt_m = *alt;
    if (last_att_) {
      r.roll_deg = geo::rad2deg(last_att_->roll_rad);
      r.pitch_deg = geo::rad2deg(last_att_->pitch_rad);
      r.yaw_deg = geo::rad2deg(last_att_->yaw_rad);
    }
    recorder_->frame(r, f.image);
  }
}

void Service::alert(uint8_t severity, const std::string& cause, const std::string& text, double now, double every_s) {
  auto it = alert_t_s_.find(cause);
  if (it != alert_t_s_.end() && now - it->second < every_s) return;
  alert_t_s_[cause] = now;
  fc_->post_statustext(severity, text);
}

void Service::start_from_saved_state(double now) {
  const SavedState& r = *restart_;
  const double age = std::max(0.0, unix_now_s() - r.wall_time_unix_s);
  const Eigen::Vector2d v_ne = r.v_ned_mps.head<2>();
  const geo::LatLon p = geo::destination({r.position.lat_deg, r.position.lon_deg},
                                         geo::rad2deg(std::atan2(v_ne.y(), v_ne.x())), v_ne.norm() * age);
  // Straight-line dead reckoning of a fixed wing that may have turned: half its speed per second.
  const double sigma = std::max(r.sigma_h_m, cfg_.min_fix_sigma_m) + 0.5 * v_ne.norm() * age + 10.0;
  const double alt = altitude_msl(now).value_or(r.position.alt_m);
  start_from({now, {p.lat_deg, p.lon_deg, alt}, sigma, {r.v_ned_mps.x(), r.v_ned_mps.y(), r.v_ned_mps.z()},
              "restart: saved state dead-reckoned", true});
}

void Service::update_lifecycle(double now, const estimation::eskf::GpsOutputSnapshot& out) {
  LifeInputs in;
  in.t_s = now;
  in.autopilot_alive = fc_->autopilot_alive();
  if (!in.autopilot_alive) autopilot_alive_since_s_ = -1.0;
  else if (autopilot_alive_since_s_ < 0) autopilot_alive_since_s_ = now;
  in.initialized = initialized_;
  in.estimate_valid = initialized_ && out.valid;
  in.invalid_reason = estimation::eskf::to_string(out.invalid_reason);
  in.camera_expected = capture_ != nullptr;
  in.camera_ok = !camera_lost_said_;
  in.relocalizing = initialized_ && pipeline_->sat_match_state() == 2;
  in.sigma_h_m = out.sigma_h_m;
  in.thermal_critical = thermal_.level() == ThermalLevel::kCritical;
  const auto t = life_.update(in);
  gps_allowed_.store(life_.gps_allowed(), std::memory_order_release);
  if (t) {
    spdlog::info("service: {} -> {}: {}", to_string(t->from), to_string(t->to), t->reason);
    const uint8_t severity = t->to == LifeState::kFailsafe ? MAV_SEVERITY_CRITICAL
                             : t->to == LifeState::kRunning || t->to == LifeState::kInit ? MAV_SEVERITY_INFO
                                                                                           : MAV_SEVERITY_WARNING;
    fc_->post_statustext(severity, std::string("orthonav: ") + to_string(t->to) + ": " + t->reason);
    sd_.status(std::string(to_string(t->to)) + ": " + t->reason);
  }
  if (t || now - last_life_status_t_s_ >= 0.5) {
    last_life_status_t_s_ = now;
    nlohmann::json hist = nlohmann::json::array();
    for (const auto& h : life_.history())
      hist.push_back({{"t_s", h.t_s - started_t_s_}, {"from", to_string(h.from)}, {"to", to_string(h.to)}, {"reason", h.reason}});
    nlohmann::json j = {{"state", to_string(life_.state())},
                        {"reason", life_.reason()},
                        {"since_s", life_.since_s() - started_t_s_},
                        {"gps_input_allowed", life_.gps_allowed()},
                        {"transitions", hist}};
    std::lock_guard lock(status_mutex_);
    life_status_ = std::move(j);
  }
}

void Service::save_state_if_due(double now, const estimation::eskf::GpsOutputSnapshot& out) {
  if (cfg_.state_file.empty() || !out.valid || now - last_save_t_s_ < 1.0) return;
  last_save_t_s_ = now;
  const auto& x = pipeline_->filter().filter().state();
  SavedState st;
  st.wall_time_unix_s = unix_now_s();
  st.position = out.position;
  st.v_ned_mps = out.v_ned_mps;
  st.sigma_h_m = out.sigma_h_m;
  const geo::EulerRad e = geo::euler_from_quat(x.q_body_to_ned);
  st.roll_rad = e.roll, st.pitch_rad = e.pitch, st.yaw_rad = e.yaw;
  st.accel_bias_mps2 = x.b_accel_mps2;
  st.gyro_bias_radps = x.b_gyro_radps;
  st.heading_offset_rad = pipeline_->heading_offset_rad();
  st.heading_offset_sigma_rad = pipeline_->heading_offset_sigma_rad();
  st.vo_scale = x.k_vo;
  st.vo_scale_sigma = pipeline_->vo_scale_sigma();
  st.camera_tilt_rad = x.b_cam_tilt_rad;
  st.camera_tilt_sigma_rad = pipeline_->camera_tilt_sigma_rad().maxCoeff();
  st.camera_time_offset_s = pipeline_->camera_time_offset_s();
  st.camera_time_offset_sigma_s = pipeline_->camera_time_offset_sigma_s();
  st.source = out.source;
  const auto& attempts = pipeline_->match_attempts();
  for (auto it = attempts.rbegin(); it != attempts.rend(); ++it)
    if (it->fused) {
      st.since_last_fix_s = now - it->t_frame_s;
      break;
    }
  {
    std::lock_guard lock(state_mutex_);
    state_to_write_ = st;
  }
  state_cv_.notify_one();
}

void Service::after_step(double now) {
  if (!initialized_) {
    // A restart with no position from the autopilot 3 s after its link is up: the saved state, dead-reckoned.
    if (restart_ && !pending_start_ && autopilot_alive_since_s_ >= 0 && now - autopilot_alive_since_s_ > 3.0 &&
        now - last_imu_t_s_ < 0.2)
      start_from_saved_state(now);
    update_lifecycle(now, estimation::eskf::GpsOutputSnapshot{});
  }
  if (!initialized_) {
    if (now - waiting_said_t_s_ >= kWaitingEveryS) {
      waiting_said_t_s_ = now;
      fc_->post_statustext(MAV_SEVERITY_WARNING, "orthonav: no start position: need GPS fix, --init or a hint");
      spdlog::warn("service: waiting for a start position (autopilot GPS 3D fix, --init, or MAV_CMD_USER_1 hint)");
    }
    return;
  }
  pipeline_->poll(std::max(last_imu_t_s_, pipeline_->filter().filter().time_s()));
  for (const auto& e : pipeline_->take_events()) {
    using K = pipeline::PipelineEvent::Kind;
    spdlog::info("pipeline: {}: {}", pipeline::to_string(e.kind), e.text);
    if (e.kind == K::kRelocalizationRequest)
      alert(MAV_SEVERITY_WARNING, "reloc_request", "orthonav: lost, send position hint (MAV_CMD_USER_1)", now);
    else if (e.kind == K::kReanchored)
      alert(MAV_SEVERITY_INFO, "reanchored", "orthonav: re-anchored on satellite imagery", now);
    else if (e.kind == K::kSearchStarted)
      alert(MAV_SEVERITY_NOTICE, "search", "orthonav: re-localizing", now);
  }
  // Keyframe -> fix fused latency, from the attempts the pipeline fused since the last look.
  const auto& attempts = pipeline_->match_attempts();
  for (; attempts_seen_ < attempts.size(); ++attempts_seen_) {
    if (!attempts[attempts_seen_].fused) continue;
    std::lock_guard lock(status_mutex_);
    fix_latency_.add(1e3 * (now - attempts[attempts_seen_].t_frame_s));
  }
  if (capture_) {
    const auto cs = capture_->stats();
    const bool lost = now - (cs.last_frame_t_s < 0 ? started_t_s_ : cs.last_frame_t_s) > kCameraLostAfterS;
    if (lost && !camera_lost_said_) {
      camera_lost_said_ = true;
      fc_->post_statustext(MAV_SEVERITY_WARNING, "orthonav: camera lost, IMU only");
      spdlog::warn("service: no camera frame for {:.0f} s: IMU only", kCameraLostAfterS);
    } else if (!lost && camera_lost_said_) {
      camera_lost_said_ = false;
      fc_->post_statustext(MAV_SEVERITY_INFO, "orthonav: camera back");
    }
  }
  const auto out = pipeline_->gps_output(now);
  update_lifecycle(now, out);
  save_state_if_due(now, out);
  if (recorder_ && out.valid && now - last_record_t_s_ >= 0.1) {
    last_record_t_s_ = now;
    recorder_->sent(out);
  }
  gps_conf_.store(out.valid ? static_cast<float>(out.confidence) : 0.0f);
  gps_drift_m_.store(static_cast<float>(out.sigma_h_m));
  sat_match_.store(static_cast<float>(pipeline_->sat_match_state()));
  // A status snapshot for the status line, at most twice a second.
  if (now - last_status_t_s_ >= 0.5) {
    last_status_t_s_ = now;
    const auto& st = pipeline_->stats();
    nlohmann::json j = {{"valid", out.valid},
                        {"invalid_reason", estimation::eskf::to_string(out.invalid_reason)},
                        {"confidence", estimation::eskf::to_string(out.confidence)},
                        {"source", out.source},
                        {"sigma_h_m", out.sigma_h_m},
                        {"lat_deg", out.position.lat_deg},
                        {"lon_deg", out.position.lon_deg},
                        {"frames", st.frames},
                        {"vo_valid", st.vo_valid},
                        {"vo_lost", st.vo_lost},
                        {"vo_reacquired", st.vo_reacquired},
                        {"match_budget_deferred", st.budget_deferred},
                        {"match_budget_capped", st.budget_capped},
                        {"texture_rejected", st.texture_rejected},
                        {"match_headings", st.yaw_hypotheses},
                        {"keyframes", st.keyframes},
                        {"matches_tried", st.matches_tried},
                        {"matches_dropped", st.matches_dropped},
                        {"thermal_skipped", st.thermal_skipped},
                        {"tilt_from_filter", st.tilt_from_filter},
                        {"tilt_from_autopilot", st.tilt_from_autopilot},
                        {"camera_tilt_deg", {pipeline_->camera_tilt_rad().x() * kDeg, pipeline_->camera_tilt_rad().y() * kDeg}},
                        {"camera_tilt_sigma_deg", {pipeline_->camera_tilt_sigma_rad().x() * kDeg,
                                                   pipeline_->camera_tilt_sigma_rad().y() * kDeg}},
                        {"ahrs_tilt_deg", {pipeline_->ahrs_tilt_rad().x() * kDeg, pipeline_->ahrs_tilt_rad().y() * kDeg}},
                        {"ahrs_tilt_sigma_deg", {pipeline_->ahrs_tilt_sigma_rad().x() * kDeg,
                                                 pipeline_->ahrs_tilt_sigma_rad().y() * kDeg}},
                        {"camera_time_offset_ms", pipeline_->camera_time_offset_s() * 1e3},
                        {"camera_time_offset_sigma_ms", pipeline_->camera_time_offset_sigma_s() * 1e3},
                        {"fixes_fused", st.fixes_fused},
                        {"fixes_rejected", st.fixes_rejected},
                        {"relocalization_requests", st.relocalization_requests},
                        {"matches_in_flight", pipeline_->matches_in_flight()}};
    std::lock_guard lock(status_mutex_);
    nav_status_ = std::move(j);
  }
}

nlohmann::json Service::status() const {
  nlohmann::json j;
  {
    std::lock_guard lock(status_mutex_);
    j["estimator"] = {{"name", pipeline_->name()},
                      {"initialised", initialized_flag_.load()},
                      {"init_source", init_source_},
                      {"nav", nav_status_},
                      {"latency", {{"exposure_to_vo_fused", vo_latency_.summary()},
                                   {"keyframe_to_fix_fused", fix_latency_.summary()}}}};
  }
  j["estimator"]["gps_conf"] = gps_conf_.load();
  j["estimator"]["drift_m"] = gps_drift_m_.load();
  j["estimator"]["sat_match"] = sat_match_.load();
  j["estimator"]["frames_processed"] = frames_processed_.load();
  j["estimator"]["frames_superseded"] = frames_superseded_.load();
  j["estimator"]["inbox_dropped"] = inbox_dropped_.load();
  {
    std::lock_guard lock(status_mutex_);
    j["lifecycle"] = life_status_;
  }
  j["api"] = api_note_;
  if (thermal_monitor_) {
    std::lock_guard lock(status_mutex_);
    j["thermal"] = thermal_status_;
    j["thermal"]["source"] = thermal_monitor_->source();
  }
  if (!cfg_.state_file.empty())
    j["state_file"] = {{"path", cfg_.state_file}, {"at_start", state_note_}, {"writes", state_writes_.load()},
                       {"write_errors", state_write_errors_.load()}};
  if (capture_) j["camera"] = camera::to_json(capture_->stats());
  if (map_) {
    const auto m = map_->stats();
    j["map"] = {{"preloaded_tiles", m.preloaded_tiles},     {"preloaded_mb", static_cast<double>(m.preloaded_bytes) / 1e6},
                {"cached_tiles", m.cached_tiles},           {"cached_mb", static_cast<double>(m.cached_bytes) / 1e6},
                {"disk_reads", m.disk_reads},               {"disk_reads_after_preload", m.disk_reads_after_preload},
                {"decode_errors", m.decode_errors}};
  }
  j["fc"] = fc_->status();
  return j;
}

int run_service(const ServiceConfig& cfg, const std::atomic<bool>& stop) {
  log_to_journal_if_under_systemd();
  Service svc(cfg);
  svc.start();
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  auto next_status = t0 + std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(cfg.status_every_s));
  while (!stop.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const auto now = clock::now();
    if (cfg.duration_s > 0 && now - t0 >= std::chrono::duration<double>(cfg.duration_s)) break;
    if (cfg.status_every_s > 0 && now >= next_status) {
      std::cout << nlohmann::json{{"status", svc.status()}}.dump() << std::endl;
      next_status += std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(cfg.status_every_s));
    }
  }
  spdlog::info("service: stopping");
  svc.stop();
  std::cout << nlohmann::json{{"final_status", svc.status()}}.dump() << std::endl;
  return 0;
}

}  // namespace orthonav::service
