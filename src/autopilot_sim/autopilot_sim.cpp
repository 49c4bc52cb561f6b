#include "autopilot_sim/autopilot_sim.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <deque>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <thread>

#include "geo/attitude.hpp"
#include "link/connection.hpp"
#include "link/link.hpp"
#include "maps/geo_raster.hpp"
#include "mavlink/frame.hpp"
#include "mavlink/messages.hpp"
#include "mavlink/parser.hpp"
#include "sim/camera.hpp"
#include "sim/imu.hpp"
#include "sim/random.hpp"
#include "sim/route.hpp"
#include "sim/trajectory.hpp"

namespace orthonav::autopilot_sim {

namespace {

using namespace mavlink;
using namespace mavlink::enums;
using Clock = std::chrono::steady_clock;

constexpr uint8_t kSysid = 1, kCompid = 1;           // the autopilot
constexpr uint8_t kGcsSysid = 255, kGcsCompid = 190;  // hints come from a ground station, routed
constexpr double kBootOffsetS = 40.0;                 // the autopilot booted before the flight began
constexpr uint16_t kMavCmdUser1 = 31010;
constexpr double kGpsInputLostS = 4.0;                // ArduPilot: no GPS_INPUT for ~4 s = GPS lost

bool in_spans(const std::vector<std::pair<double, double>>& spans, double t) {
  return std::any_of(spans.begin(), spans.end(), [t](const auto& s) { return t >= s.first && t < s.second; });
}

double isa_pressure_hpa(double alt_m) { return 1013.25 * std::pow(1.0 - alt_m / 44330.77, 1.0 / 0.190263); }

// Unix time (s) of a GPS (week, ms of week) time.
double unix_from_gps(uint16_t week, uint32_t ms, int leap_s = 18) {
  return 315964800.0 + week * 604800.0 + ms * 1e-3 - leap_s;
}

int16_t sat16(double v) { return static_cast<int16_t>(std::clamp(std::lround(v), -32767L, 32767L)); }

struct Incoming {
  Frame frame;
  Clock::time_point arrival;
};

// Streams as ArduPilot serves them: off until asked for, then at the requested interval.
struct Streams {
  std::map<uint32_t, double> interval_s;
  std::map<uint32_t, double> next_due_s;
  static bool supported(uint32_t id) {
    switch (id) {
      case RawImu::kId: case Attitude::kId: case ScaledPressure::kId: case VfrHud::kId: case GlobalPositionInt::kId:
      case GpsRawInt::kId: case EkfStatusReport::kId: case SystemTime::kId: case Simstate::kId: case SimState::kId:
        return true;
      default:
        return false;
    }
  }
  void set(uint32_t id, double interval, double now) {
    if (interval <= 0) {
      interval_s.erase(id);
      next_due_s.erase(id);
      return;
    }
    interval_s[id] = interval;
    next_due_s[id] = now;
  }
  bool due(uint32_t id, double now) {
    auto it = interval_s.find(id);
    if (it == interval_s.end()) return false;
    double& next = next_due_s[id];
    if (now + 1e-9 < next) return false;
    next = std::max(next + it->second, now);  // never bursts to catch up
    return true;
  }
};

// The data-stream groups of REQUEST_DATA_STREAM, as ArduPilot maps them.
std::vector<uint32_t> stream_group(uint8_t id) {
  switch (id) {
    case MAV_DATA_STREAM_RAW_SENSORS: return {RawImu::kId, ScaledPressure::kId};
    case MAV_DATA_STREAM_EXTENDED_STATUS: return {GpsRawInt::kId};
    case MAV_DATA_STREAM_POSITION: return {GlobalPositionInt::kId};
    case MAV_DATA_STREAM_EXTRA1: return {Attitude::kId, Simstate::kId};
    case MAV_DATA_STREAM_EXTRA2: return {VfrHud::kId};
    case MAV_DATA_STREAM_EXTRA3: return {EkfStatusReport::kId, SystemTime::kId};
    case MAV_DATA_STREAM_ALL:
      return {RawImu::kId, ScaledPressure::kId, GpsRawInt::kId, GlobalPositionInt::kId, Attitude::kId, Simstate::kId,
              VfrHud::kId, EkfStatusReport::kId, SystemTime::kId};
    default: return {};
  }
}

void validate(const AutopilotSimConfig& c) {
  auto bad = [](const std::string& s) { throw std::runtime_error("autopilot-sim: " + s); };
  if (c.map_path.empty()) bad("give --map (the imagery the flight must stay over)");
  if (c.out_dir.empty()) bad("give --out DIR for score.json");
  if (!(c.duration_s > 0 && c.duration_s <= 4 * 3600)) bad("--duration-s must be in (0, 14400]");
  if (!(c.altitude_agl_m >= 30 && c.altitude_agl_m <= 3000)) bad("--altitude-m must be 30..3000 m above ground");
  if (!(c.model_rate_hz >= 100 && c.model_rate_hz <= 1000)) bad("model rate must be 100..1000 Hz");
  for (const auto& s : c.blank_spans_s)
    if (!(s.second > s.first)) bad("each --blank must be START:END with END > START");
  for (const auto& s : c.outages_s)
    if (!(s.second > s.first)) bad("each --outage must be START:END with END > START");
}

}  // namespace

std::map<std::string, float> default_autopilot_params() {
  return {{"AHRS_EKF_TYPE", 3},    {"EK3_SRC1_POSXY", 3},  {"EK3_SRC1_VELXY", 3},  {"EK3_SRC1_POSZ", 1},
          {"GPS1_TYPE", 14},       {"GPS2_TYPE", 0},       {"GPS1_DELAY_MS", 100}, {"GPS2_DELAY_MS", 0},
          {"GPS_AUTO_SWITCH", 1},  {"GPS_PRIMARY", 0},     {"SERIAL0_PROTOCOL", 2}, {"SERIAL0_BAUD", 115},
          {"SERIAL1_PROTOCOL", 2}, {"SERIAL1_BAUD", 57},   {"SERIAL2_PROTOCOL", 2}, {"SERIAL2_BAUD", 921},
          {"SERIAL3_PROTOCOL", 5}, {"SERIAL3_BAUD", 230},  {"SERIAL4_PROTOCOL", -1}, {"SERIAL4_BAUD", 57},
          {"SERIAL5_PROTOCOL", -1}, {"SERIAL5_BAUD", 57},  {"SERIAL6_PROTOCOL", -1}, {"SERIAL6_BAUD", 57},
          {"SERIAL7_PROTOCOL", -1}, {"SERIAL7_BAUD", 57}};
}

nlohmann::json run_autopilot_sim(const AutopilotSimConfig& c, const std::atomic<bool>& stop) {
  validate(c);
  // --- the flight, planned exactly as `orthonav simulate` plans it ---
  const geo::CameraModel camera = sim::make_nadir_camera(960, 720, 60.0);
  std::vector<sim::Waypoint> route;
  if (!c.route_file.empty()) route = sim::parse_route_file(c.route_file);
  sim::FlightSetup setup;
  setup.params.airspeed_command_mps = std::clamp(c.speed_mps, setup.params.limits.min_airspeed_mps,
                                                 setup.params.limits.max_airspeed_mps);
  setup.params.wind = sim::WindModel(c.wind_speed_mps, c.wind_from_deg, 0.3 + 0.1 * c.wind_speed_mps,
                                     sim::derive_seed(c.seed, "wind"));
  setup.alt_agl_m = c.altitude_agl_m;
  setup.ground_elevation_m = c.ground_elevation_m;
  setup.duration_s = c.duration_s;
  setup.imu_rate_hz = c.model_rate_hz;
  setup.camera = camera;
  for (int n = 0;; ++n) {
    const double t = (n + 0.5) / 3.0;
    if (t > c.duration_s) break;
    setup.frame_times_s.push_back(t);
  }
  if (route.empty()) {
    const double gsd = c.altitude_agl_m / camera.fx_px;
    maps::RasterOpenOptions opt;
    opt.target_gsd_m = std::max(2.0, 4.0 * gsd);  // only the coverage matters here
    std::vector<maps::GeoRaster> rasters;
    rasters.push_back(maps::GeoRaster::open(c.map_path, opt));
    if (!c.render_from_path.empty() && c.render_from_path != c.map_path)
      rasters.push_back(maps::GeoRaster::open(c.render_from_path, opt));
    std::vector<const maps::GeoRaster*> ptrs;
    for (const auto& r : rasters) ptrs.push_back(&r);
    const sim::CoverageMap coverage(ptrs, std::clamp(4.0 * rasters.front().native_gsd_m(), 5.0, 20.0));
    const sim::PlannedRoute planned = sim::plan_automatic_route(coverage, setup, sim::derive_seed(c.seed, "route"));
    route = planned.route;
    setup.params.guidance = planned.guidance;
  }
  const geo::LocalFrame frame = sim::flight_frame(route, c.ground_elevation_m);
  sim::FlightParams params = setup.params;
  params.ground_down_m = 0.0;
  const std::vector<sim::PlanItem> plan = sim::to_plan(route, frame, c.altitude_agl_m);
  sim::FlightModel model(plan, params, c.model_rate_hz);
  const double dt = model.dt_s();
  sim::ImuErrorGenerator imu_errors(sim::ImuNoiseModel::mems(), sim::derive_seed(c.seed, "imu"), dt);
  sim::TelemetryNoiseModel telemetry_model;
  telemetry_model.roll_pitch_slow_sigma_rad = c.ahrs_slow_tilt_deg * std::numbers::pi / 180.0;
  sim::TelemetrySynth telemetry(telemetry_model, sim::derive_seed(c.seed, "telemetry"));
  sim::Rng rng(sim::derive_seed(c.seed, "autopilot"));
  const double baro_weather_offset_m = rng.normal(30.0);  // pressure altitude vs MSL today

  std::filesystem::create_directories(c.out_dir);
  std::ofstream gps_csv(c.out_dir / "gps_input.csv");
  gps_csv << "t_s,lat_deg,lon_deg,alt_m,horiz_accuracy_m,fix_type,satellites,error_m,age_ms\n";
  std::ofstream truth_csv(c.out_dir / "truth.csv");
  truth_csv << "t_s,lat_deg,lon_deg,alt_m,roll_deg,pitch_deg,yaw_deg\n";
  std::ofstream text_csv(c.out_dir / "statustext.csv");
  text_csv << "t_s,severity,text\n";

  // --- the link ---
  std::mutex in_mutex;
  std::vector<Incoming> incoming;
  Parser parser;
  link::LinkOptions lo;
  lo.name = "autopilot-sim";
  link::Link lk(link::make_transport(link::parse_connection(c.listen)), lo,
                [&](std::span<const uint8_t> bytes, Clock::time_point arrival) {
                  std::lock_guard lock(in_mutex);
                  parser.push(bytes, [&](const Frame& f) { incoming.push_back({f, arrival}); });
                });
  lk.start();
  spdlog::info("autopilot-sim: waiting for a client on {}", c.listen);
  const auto wait_until = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(c.wait_for_client_s));
  while (!lk.connected() && !stop.load() && Clock::now() < wait_until) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  if (!lk.connected()) {
    lk.stop();
    throw std::runtime_error("autopilot-sim: no client connected to " + c.listen + " within " +
                             std::to_string(static_cast<int>(c.wait_for_client_s)) + " s");
  }
  spdlog::info("autopilot-sim: client connected; flying {} s", c.duration_s);

  uint8_t seq = 0;
  auto send = [&](const auto& m, uint8_t sysid = kSysid, uint8_t compid = kCompid) {
    const EncodedFrame f = encode(m, FrameHeader{seq, sysid, compid});
    if (lk.send(f.bytes()) == link::SendResult::kSent) ++seq;
  };

  Streams streams;
  const auto t_start = Clock::now();
  // Sim time 0 on the wall clock: lets a client relate what it saw (e.g. /localize answers) to truth.csv.
  const double started_unix_s = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  auto sim_time = [&](Clock::time_point tp) { return std::chrono::duration<double>(tp - t_start).count(); };
  std::deque<sim::TruthState> truth_ring;  // the last seconds, to interpolate truth at arrivals
  auto truth_at = [&](double t) -> Eigen::Vector3d {
    if (truth_ring.empty()) return Eigen::Vector3d::Zero();
    if (t <= truth_ring.front().t_s) return truth_ring.front().p_ned_m;
    for (std::size_t i = 1; i < truth_ring.size(); ++i) {
      if (truth_ring[i].t_s >= t) {
        const auto& a = truth_ring[i - 1];
        const auto& b = truth_ring[i];
        const double f = (t - a.t_s) / (b.t_s - a.t_s);
        return a.p_ned_m + f * (b.p_ned_m - a.p_ned_m);
      }
    }
    return truth_ring.back().p_ned_m;
  };

  // What the autopilot believes (GLOBAL_POSITION_INT, and guidance with --navigate-on-gps-input):
  // its own GPS while that has a fix; then the latest GPS_INPUT carried forward with its velocity;
  // without GPS_INPUT, dead reckoning on airspeed and heading (it does not know the wind).
  struct Belief {
    Eigen::Vector3d p_ned_m = Eigen::Vector3d::Zero();
    Eigen::Vector2d v_ne_mps = Eigen::Vector2d::Zero();
    double t_s = 0.0;
    bool absolute = false;
  } belief;
  struct LastGpsInput {
    double t_s = -1e9;
    Eigen::Vector3d p_ned_m;
    Eigen::Vector2d v_ne_mps;
    bool used = false;
  } last_gi;

  std::vector<ReceivedFix> received;
  std::vector<Outage> outages;
  for (const auto& o : c.outages_s) outages.push_back({o.first, o.second});
  std::optional<uint8_t> companion_sysid, companion_compid;
  std::size_t next_hint = 0;
  nlohmann::json hints_json = nlohmann::json::array();
  std::map<std::string, uint64_t> named_values;
  uint64_t statustexts = 0, gps_inputs_other_id = 0, commands = 0;
  std::vector<dataset::ImuSample> imu_accum;
  sim::AutopilotReport report{}, report_error{};  // sent; its error against the truth (refreshed at 10 Hz)
  double next_report_s = 0.0, next_truth_log_s = 0.0, next_heartbeat_s = 0.0, next_cloud_s = 0.0;
  int last_plan_index = model.state().plan_index;
  std::vector<int> items_reached(plan.size(), 0);
  std::vector<double> route_distance_m;  // 10 Hz

  std::map<std::string, float> ap_params = default_autopilot_params();
  for (const auto& [name, value] : c.param_overrides) {
    if (value) ap_params[name] = *value;
    else ap_params.erase(name);
  }
  uint64_t param_requests = 0;

  auto handle = [&](const Incoming& in, double now_sim) {
    const Frame& f = in.frame;
    switch (f.msgid) {
      case ParamRequestRead::kId: {
        const auto m = *f.as<ParamRequestRead>();
        if (m.target_system != kSysid) break;
        ++param_requests;
        std::string name(m.param_id.begin(), m.param_id.end());
        name = name.substr(0, name.find('\0'));
        auto it = m.param_index >= 0 && static_cast<std::size_t>(m.param_index) < ap_params.size()
                      ? std::next(ap_params.begin(), m.param_index)
                      : ap_params.find(name);
        if (it == ap_params.end()) break;  // as ArduPilot: no answer for a name it does not have
        ParamValue v;
        std::copy_n(it->first.begin(), std::min<std::size_t>(16, it->first.size()), v.param_id.begin());
        v.param_value = it->second;
        v.param_type = MAV_PARAM_TYPE_REAL32;
        v.param_count = static_cast<uint16_t>(ap_params.size());
        v.param_index = static_cast<uint16_t>(std::distance(ap_params.begin(), it));
        send(v);
        break;
      }
      case Heartbeat::kId:
        if (f.compid != kCompid || f.sysid != kSysid) {
          companion_sysid = f.sysid;
          companion_compid = f.compid;
        }
        break;
      case CommandLong::kId: {
        const auto m = *f.as<CommandLong>();
        if (m.target_system != 0 && m.target_system != kSysid) break;
        ++commands;
        CommandAck ack;
        ack.command = m.command;
        ack.target_system = f.sysid;
        ack.target_component = f.compid;
        if (m.command == MAV_CMD_SET_MESSAGE_INTERVAL) {
          const auto id = static_cast<uint32_t>(m.param1);
          if (id == HighresImu::kId) {
            ack.result = MAV_RESULT_DENIED;  // ArduPlane refuses HIGHRES_IMU
          } else if (!Streams::supported(id)) {
            ack.result = MAV_RESULT_UNSUPPORTED;
          } else {
            const double interval = m.param2 < 0 ? 0.0 : (m.param2 == 0 ? 0.1 : m.param2 * 1e-6);
            streams.set(id, interval, now_sim);
            ack.result = MAV_RESULT_ACCEPTED;
          }
        } else {
          ack.result = MAV_RESULT_UNSUPPORTED;
        }
        send(ack);
        break;
      }
      case RequestDataStream::kId: {
        const auto m = *f.as<RequestDataStream>();
        for (uint32_t id : stream_group(m.req_stream_id))
          streams.set(id, m.start_stop && m.req_message_rate > 0 ? 1.0 / m.req_message_rate : 0.0, now_sim);
        break;
      }
      case CommandAck::kId: {
        const auto m = *f.as<CommandAck>();
        if (m.command == kMavCmdUser1)
          for (auto& h : hints_json)
            if (!h.contains("ack_result")) {
              h["ack_result"] = m.result;
              h["ack_after_s"] = now_sim - h["sent_s"].get<double>();
              break;
            }
        break;
      }
      case Statustext::kId: {
        const auto m = *f.as<Statustext>();
        std::string text(m.text.begin(), m.text.end());
        text = text.substr(0, text.find('\0'));
        ++statustexts;
        char line[16];
        std::snprintf(line, sizeof line, "%.3f", now_sim);
        text_csv << line << "," << int(m.severity) << ",\"" << text << "\"\n";
        break;
      }
      case NamedValueFloat::kId: {
        const auto m = *f.as<NamedValueFloat>();
        std::string name(m.name.begin(), m.name.end());
        ++named_values[name.substr(0, name.find('\0'))];
        break;
      }
      case GpsInput::kId: {
        const auto m = *f.as<GpsInput>();
        if (m.gps_id != 0) {
          ++gps_inputs_other_id;
          break;
        }
        const double t_arr = sim_time(in.arrival);
        const geo::LatLonAlt lla{m.lat * 1e-7, m.lon * 1e-7, m.alt};
        const Eigen::Vector3d p = frame.to_ned(lla);
        const Eigen::Vector3d tr = truth_at(t_arr);
        ReceivedFix rf;
        rf.t_s = t_arr;
        rf.error_m = (p - tr).head<2>().norm();
        rf.horiz_accuracy_m = m.horiz_accuracy;
        rf.fix_type = m.fix_type;
        rf.satellites = m.satellites_visible;
        const double arrival_unix =
            std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count() -
            std::chrono::duration<double>(Clock::now() - in.arrival).count();
        rf.age_ms = m.time_week > 0 ? 1e3 * (arrival_unix - unix_from_gps(m.time_week, m.time_week_ms)) : std::nan("");
        received.push_back(rf);
        char line[200];
        std::snprintf(line, sizeof line, "%.4f,%.8f,%.8f,%.2f,%.2f,%d,%d,%.2f,%.1f\n", t_arr, lla.lat_deg, lla.lon_deg,
                      lla.alt_m, rf.horiz_accuracy_m, rf.fix_type, rf.satellites, rf.error_m, rf.age_ms);
        gps_csv << line;
        // EKF3 uses a 3D fix with >= 6 satellites.
        if (m.fix_type >= 3 && m.satellites_visible >= 6 && (m.ignore_flags & GPS_INPUT_IGNORE_FLAG_VEL_HORIZ) == 0) {
          last_gi = {t_arr, p, Eigen::Vector2d(m.vn, m.ve), true};
        }
        break;
      }
      default:
        break;
    }
  };

  const long n_ticks = static_cast<long>(std::floor(c.duration_s / dt));
  sim::TruthState s = model.state();
  Eigen::Vector3d body_rate_radps = Eigen::Vector3d::Zero();  // the true rate over the last tick (SIM_STATE)
  for (long k = 0; k < n_ticks && !stop.load(); ++k) {
    const double t = static_cast<double>(k) * dt;
    std::this_thread::sleep_until(t_start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(t)));
    std::vector<Incoming> batch;
    {
      std::lock_guard lock(in_mutex);
      batch.swap(incoming);
    }
    for (const auto& in : batch) handle(in, t);

    truth_ring.push_back(s);
    while (static_cast<double>(truth_ring.size()) > 2.0 / dt) truth_ring.pop_front();
    const bool own_gps = c.gps_jam_at_s > 0 && t < c.gps_jam_at_s;
    const bool outage = in_spans(c.outages_s, t);

    // The autopilot's belief.
    const Eigen::Vector2d wind_ne = params.wind.mean_ned_mps().head<2>();
    if (own_gps) {
      belief = {s.p_ned_m, s.v_ned_mps.head<2>(), t, true};
    } else if (last_gi.used && t - last_gi.t_s < kGpsInputLostS) {
      const double age = t - last_gi.t_s;
      belief = {last_gi.p_ned_m + Eigen::Vector3d(last_gi.v_ne_mps.x(), last_gi.v_ne_mps.y(), 0.0) * age,
                last_gi.v_ne_mps, t, true};
      belief.p_ned_m.z() = s.p_ned_m.z();
    } else {
      const double step = t - belief.t_s;
      const Eigen::Vector2d v_air = s.v_ned_mps.head<2>() - wind_ne;
      belief.p_ned_m.head<2>() += v_air * step;
      belief.p_ned_m.z() = s.p_ned_m.z();
      belief.v_ne_mps = v_air;
      belief.t_s = t;
      belief.absolute = false;
    }

    if (!outage) {
      if (t >= next_heartbeat_s) {
        next_heartbeat_s += 1.0;
        Heartbeat hb;
        hb.type = MAV_TYPE_FIXED_WING;
        hb.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA;
        hb.base_mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED;
        hb.custom_mode = 10;  // AUTO
        hb.system_status = MAV_STATE_ACTIVE;
        hb.mavlink_version = 3;
        send(hb);
      }
      if (t >= next_cloud_s) {
        next_cloud_s += 0.2;
        NamedValueFloat nv;
        nv.time_boot_ms = static_cast<uint32_t>((t + kBootOffsetS) * 1e3);
        const std::string name = "sim_cloud";
        std::copy(name.begin(), name.end(), nv.name.begin());
        nv.value = in_spans(c.blank_spans_s, t) ? 1.0f : 0.0f;
        send(nv);
      }
    }
    // The AHRS and baro errors refresh at 10 Hz (their noise is correlated over that); what is sent is
    // the current truth plus them, as an EKF's output is current at its stamp (holding the whole
    // report would make ATTITUDE lag the aircraft by 50 ms on average, in turns a degree).
    const double alt_true_m = frame.from_ned(s.p_ned_m).alt_m;
    const geo::EulerRad e_true = geo::euler_from_quat(s.q_body_to_ned);
    if (t >= next_report_s) {
      next_report_s += 0.1;
      const sim::AutopilotReport r = telemetry.report(t, alt_true_m, s.q_body_to_ned);
      report_error = {r.alt_m - alt_true_m, r.roll_deg - geo::rad2deg(e_true.roll), r.pitch_deg - geo::rad2deg(e_true.pitch),
                      std::remainder(r.yaw_deg - geo::rad2deg(e_true.yaw), 360.0)};
    }
    report = {alt_true_m + report_error.alt_m, geo::rad2deg(e_true.roll) + report_error.roll_deg,
              geo::rad2deg(e_true.pitch) + report_error.pitch_deg,
              std::remainder(geo::rad2deg(e_true.yaw) + report_error.yaw_deg, 360.0)};
    const uint32_t boot_ms = static_cast<uint32_t>((t + kBootOffsetS) * 1e3);
    const geo::LatLonAlt lla = frame.from_ned(s.p_ned_m);
    if (!outage) {
      if (streams.due(RawImu::kId, t) && !imu_accum.empty()) {
        Eigen::Vector3d g = Eigen::Vector3d::Zero(), a = Eigen::Vector3d::Zero();
        for (const auto& i : imu_accum) {
          g += i.gyro_radps;
          a += i.accel_mps2;
        }
        g /= static_cast<double>(imu_accum.size());
        a /= static_cast<double>(imu_accum.size());
        RawImu m;  // ArduPilot's scaled units: mG and mrad/s
        m.time_usec = static_cast<uint64_t>((imu_accum.front().t_s + kBootOffsetS) * 1e6);
        m.xacc = sat16(a.x() / 9.80665 * 1e3);
        m.yacc = sat16(a.y() / 9.80665 * 1e3);
        m.zacc = sat16(a.z() / 9.80665 * 1e3);
        m.xgyro = sat16(g.x() * 1e3);
        m.ygyro = sat16(g.y() * 1e3);
        m.zgyro = sat16(g.z() * 1e3);
        send(m);
        imu_accum.clear();
      }
      if (streams.due(Attitude::kId, t)) {
        Attitude m;
        m.time_boot_ms = boot_ms;
        m.roll = static_cast<float>(geo::deg2rad(report.roll_deg));
        m.pitch = static_cast<float>(geo::deg2rad(report.pitch_deg));
        m.yaw = static_cast<float>(geo::deg2rad(report.yaw_deg));
        send(m);
      }
      if (streams.due(ScaledPressure::kId, t)) {
        ScaledPressure m;
        m.time_boot_ms = boot_ms;
        m.press_abs = static_cast<float>(isa_pressure_hpa(report.alt_m + baro_weather_offset_m));
        m.temperature = 1500;
        send(m);
      }
      if (streams.due(VfrHud::kId, t)) {
        VfrHud m;
        m.airspeed = static_cast<float>(s.airspeed_mps);
        m.groundspeed = static_cast<float>(s.v_ned_mps.head<2>().norm());
        m.heading = static_cast<int16_t>(std::lround(std::fmod(geo::rad2deg(s.heading_rad) + 360.0, 360.0)));
        m.throttle = 55;
        m.alt = static_cast<float>(report.alt_m);  // baro-derived, referenced at home
        m.climb = static_cast<float>(-s.v_ned_mps.z());
        send(m);
      }
      if (streams.due(GlobalPositionInt::kId, t)) {
        GlobalPositionInt m;
        m.time_boot_ms = boot_ms;
        const geo::LatLonAlt b = frame.from_ned(belief.p_ned_m);
        // No origin yet (never had a fix): ArduPilot reports 0, 0.
        const bool has_origin = c.gps_jam_at_s > 0 || last_gi.used;
        m.lat = has_origin ? static_cast<int32_t>(std::lround(b.lat_deg * 1e7)) : 0;
        m.lon = has_origin ? static_cast<int32_t>(std::lround(b.lon_deg * 1e7)) : 0;
        m.alt = static_cast<int32_t>(std::lround(report.alt_m * 1e3));
        m.relative_alt = static_cast<int32_t>(std::lround(c.altitude_agl_m * 1e3));
        m.vx = static_cast<int16_t>(std::lround(belief.v_ne_mps.x() * 100));
        m.vy = static_cast<int16_t>(std::lround(belief.v_ne_mps.y() * 100));
        m.vz = static_cast<int16_t>(std::lround(s.v_ned_mps.z() * 100));
        m.hdg = static_cast<uint16_t>(std::lround(std::fmod(geo::rad2deg(s.heading_rad) + 360.0, 360.0) * 100));
        send(m);
      }
      if (streams.due(GpsRawInt::kId, t)) {
        GpsRawInt m;  // GPS1, the aircraft's own receiver
        m.time_usec = static_cast<uint64_t>((t + kBootOffsetS) * 1e6);
        if (own_gps) {
          m.fix_type = 3;
          m.lat = static_cast<int32_t>(std::lround(lla.lat_deg * 1e7));
          m.lon = static_cast<int32_t>(std::lround(lla.lon_deg * 1e7));
          m.alt = static_cast<int32_t>(std::lround(lla.alt_m * 1e3));
          m.eph = 90;
          m.epv = 150;
          m.h_acc = 1500;
          m.satellites_visible = 14;
          const double gs = s.v_ned_mps.head<2>().norm();
          m.vel = static_cast<uint16_t>(std::lround(gs * 100));
          m.cog = static_cast<uint16_t>(std::lround(std::fmod(geo::rad2deg(std::atan2(s.v_ned_mps.y(), s.v_ned_mps.x())) + 360.0, 360.0) * 100));
        } else {
          m.fix_type = 1;  // jammed: no fix
          m.eph = m.epv = UINT16_MAX;
          m.vel = m.cog = UINT16_MAX;
        }
        send(m);
      }
      if (streams.due(EkfStatusReport::kId, t)) {
        EkfStatusReport m;
        m.flags = static_cast<uint16_t>(1 | 2 | 4 | 8 | 32 | (belief.absolute ? 16 : 128));
        send(m);
      }
      if (streams.due(SystemTime::kId, t)) {
        SystemTime m;
        m.time_unix_usec = static_cast<uint64_t>(
            std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
        m.time_boot_ms = boot_ms;
        send(m);
      }
      const geo::EulerRad e = geo::euler_from_quat(s.q_body_to_ned);
      if (streams.due(SimState::kId, t)) {
        SimState m;
        m.q1 = static_cast<float>(s.q_body_to_ned.w());
        m.q2 = static_cast<float>(s.q_body_to_ned.x());
        m.q3 = static_cast<float>(s.q_body_to_ned.y());
        m.q4 = static_cast<float>(s.q_body_to_ned.z());
        m.roll = static_cast<float>(e.roll);
        m.pitch = static_cast<float>(e.pitch);
        m.yaw = static_cast<float>(e.yaw);
        m.lat = static_cast<float>(lla.lat_deg);
        m.lon = static_cast<float>(lla.lon_deg);
        m.lat_int = static_cast<int32_t>(std::lround(lla.lat_deg * 1e7));
        m.lon_int = static_cast<int32_t>(std::lround(lla.lon_deg * 1e7));
        m.alt = static_cast<float>(lla.alt_m);
        m.vn = static_cast<float>(s.v_ned_mps.x());
        m.ve = static_cast<float>(s.v_ned_mps.y());
        m.vd = static_cast<float>(s.v_ned_mps.z());
        m.xgyro = static_cast<float>(body_rate_radps.x());
        m.ygyro = static_cast<float>(body_rate_radps.y());
        m.zgyro = static_cast<float>(body_rate_radps.z());
        send(m);
      }
      if (streams.due(Simstate::kId, t)) {
        Simstate m;
        m.roll = static_cast<float>(e.roll);
        m.pitch = static_cast<float>(e.pitch);
        m.yaw = static_cast<float>(e.yaw);
        m.lat = static_cast<int32_t>(std::lround(lla.lat_deg * 1e7));
        m.lng = static_cast<int32_t>(std::lround(lla.lon_deg * 1e7));
        send(m);
      }
      // Operator hints, routed from the ground station to the companion computer.
      while (next_hint < c.hints.size() && t >= c.hints[next_hint].t_s) {
        const HintPlan& h = c.hints[next_hint++];
        const geo::LatLonAlt hp = frame.from_ned(s.p_ned_m + Eigen::Vector3d(h.offset_m, 0, 0));
        CommandLong m;
        m.command = kMavCmdUser1;
        m.target_system = companion_sysid.value_or(kSysid);
        m.target_component = companion_compid.value_or(191);
        m.param5 = static_cast<float>(hp.lat_deg);
        m.param6 = static_cast<float>(hp.lon_deg);
        send(m, kGcsSysid, kGcsCompid);
        hints_json.push_back({{"sent_s", t}, {"lat_deg", hp.lat_deg}, {"lon_deg", hp.lon_deg}, {"offset_m", h.offset_m}});
        spdlog::info("autopilot-sim: operator hint sent at {:.1f} s ({:.0f} m from truth)", t, h.offset_m);
      }
    }
    if (t >= next_truth_log_s) {
      next_truth_log_s += 0.1;
      const geo::EulerRad e = geo::euler_from_quat(s.q_body_to_ned);
      char line[200];
      std::snprintf(line, sizeof line, "%.3f,%.8f,%.8f,%.2f,%.3f,%.3f,%.3f\n", t, lla.lat_deg, lla.lon_deg, lla.alt_m,
                    geo::rad2deg(e.roll), geo::rad2deg(e.pitch), geo::rad2deg(e.yaw));
      truth_csv << line;
      // How far the aircraft is from its route (the nearest leg of the closed waypoint loop).
      if (plan.size() >= 2) {
        double best = 1e300;
        for (std::size_t i = 0; i < plan.size(); ++i) {
          const Eigen::Vector2d a = plan[i].ne_m, b = plan[(i + 1) % plan.size()].ne_m, p = s.p_ned_m.head<2>();
          const Eigen::Vector2d ab = b - a;
          const double u = ab.squaredNorm() > 1 ? std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0) : 0.0;
          best = std::min(best, (p - (a + u * ab)).norm());
        }
        route_distance_m.push_back(best);
      }
    }
    if (s.plan_index != last_plan_index) {
      if (last_plan_index >= 0 && last_plan_index < static_cast<int>(items_reached.size())) ++items_reached[last_plan_index];
      last_plan_index = s.plan_index;
    }

    // Step the world: guidance on the truth, or on what the autopilot believes.
    if (c.navigate_on_gps_input) model.step(belief.p_ned_m.head<2>(), belief.v_ne_mps);
    else model.step();
    const sim::TruthState next = model.state();
    dataset::ImuSample exact;
    exact.t_s = t;
    exact.gyro_radps = geo::quat_log(s.q_body_to_ned.conjugate() * next.q_body_to_ned) / dt;
    exact.accel_mps2 = s.q_body_to_ned.conjugate() * ((next.v_ned_mps - s.v_ned_mps) / dt - Eigen::Vector3d(0, 0, 9.80665));
    body_rate_radps = exact.gyro_radps;
    imu_accum.push_back(imu_errors.apply(exact));
    if (imu_accum.size() > 64) imu_accum.erase(imu_accum.begin());  // nobody asked for RAW_IMU
    s = next;
  }
  const double flown_s = sim_time(Clock::now());
  lk.stop();

  nlohmann::json score = score_gps_input(received, outages, c.score_after_s, std::min(flown_s, c.duration_s));
  score["hints"] = hints_json;
  score["statustexts"] = statustexts;
  score["named_value_float"] = named_values;
  score["commands_received"] = commands;
  score["started_unix_s"] = started_unix_s;
  score["param_requests"] = param_requests;
  score["gps_input_other_gps_id"] = gps_inputs_other_id;
  score["gps_input_total"] = received.size();
  score["navigate_on_gps_input"] = c.navigate_on_gps_input;
  int reached = 0;
  for (int n : items_reached) reached += n > 0;
  std::sort(route_distance_m.begin(), route_distance_m.end());
  const auto at = [&](double q) {
    return route_distance_m.empty() ? 0.0 : route_distance_m[static_cast<std::size_t>(q * static_cast<double>(route_distance_m.size() - 1))];
  };
  score["route"] = {{"items", plan.size()}, {"items_reached", reached}, {"distance_p95_m", at(0.95)},
                    {"distance_max_m", at(1.0)}};
  score["flown_s"] = flown_s;
  std::ofstream(c.out_dir / "score.json") << score.dump(2) << "\n";
  spdlog::info("autopilot-sim: {} GPS_INPUT messages; within 20 m {:.1f} %, median {:.1f} m; score in {}",
               received.size(), 100 * score["within_20m"].get<double>(), score["median_m"].get<double>(),
               (c.out_dir / "score.json").string());
  return score;
}

}  // namespace orthonav::autopilot_sim
