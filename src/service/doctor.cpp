#include "service/doctor.hpp"

#include <sys/statvfs.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <future>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include "api/api.hpp"
#include "camera/camera_check.hpp"
#include "camera/camera_config.hpp"
#include "camera/frame_source.hpp"
#include "geo/geo.hpp"
#include "link/connection.hpp"
#include "maps/dem.hpp"
#include "maps/tiled_map.hpp"
#include "mavlink/messages.hpp"

namespace orthonav::service {

namespace fs = std::filesystem;
using namespace mavlink::enums;

const char* to_string(Verdict v) {
  switch (v) {
    case Verdict::kPass: return "PASS";
    case Verdict::kWarn: return "WARN";
    case Verdict::kFail: return "FAIL";
    case Verdict::kSkip: return "SKIP";
  }
  return "?";
}

int DoctorReport::count(Verdict v) const {
  return static_cast<int>(std::count_if(items.begin(), items.end(), [v](const DoctorItem& i) { return i.verdict == v; }));
}

nlohmann::json DoctorReport::to_json() const {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& i : items) {
    nlohmann::json e = {{"name", i.name}, {"verdict", to_string(i.verdict)}, {"detail", i.detail}};
    if (!i.fix.empty()) e["fix"] = i.fix;
    j.push_back(e);
  }
  return {{"ready", ready()}, {"failed", count(Verdict::kFail)}, {"warnings", count(Verdict::kWarn)}, {"items", j}};
}

std::string DoctorReport::to_text() const {
  std::ostringstream o;
  std::size_t width = 0;
  for (const auto& i : items) width = std::max(width, i.name.size());
  for (const auto& i : items) {
    o << "  " << to_string(i.verdict) << "  " << i.name << std::string(width - i.name.size() + 2, ' ') << i.detail << "\n";
    if (!i.fix.empty() && i.verdict != Verdict::kPass)
      o << "        " << std::string(width + 2, ' ') << "fix: " << i.fix << "\n";
  }
  const int failed = count(Verdict::kFail), warned = count(Verdict::kWarn);
  o << failed << " failed, " << warned << (warned == 1 ? " warning" : " warnings") << ": "
    << (failed ? "NOT ready to fly" : warned ? "ready to fly, read the warnings" : "ready to fly") << "\n";
  return o.str();
}

// --- autopilot parameters ---

namespace {

std::string gps_param(int instance, const char* suffix) { return "GPS" + std::to_string(instance) + "_" + suffix; }

// ArduPilot before 4.6 named the GPS parameters GPS_TYPE / GPS_TYPE2, GPS_DELAY_MS / GPS_DELAY_MS2.
std::string legacy_name(const std::string& modern) {
  for (const char* suffix : {"TYPE", "DELAY_MS"}) {
    for (int n = 1; n <= 2; ++n)
      if (modern == gps_param(n, suffix)) return std::string("GPS_") + suffix + (n == 1 ? "" : "2");
  }
  return "";
}

std::string value_text(float v) {
  char buf[32];
  if (std::fabs(v - std::round(v)) < 1e-6f) std::snprintf(buf, sizeof buf, "%.0f", static_cast<double>(v));
  else std::snprintf(buf, sizeof buf, "%.3g", static_cast<double>(v));
  return buf;
}

const char* gps_type_name(int t) {
  switch (t) {
    case 0: return "none";
    case 1: return "auto";
    case 2: return "u-blox";
    case 5: return "NMEA";
    case 9: return "DroneCAN";
    case 14: return "MAVLink";
    default: return "another receiver";
  }
}

struct Lookup {
  const std::map<std::string, float>& p;
  // The modern name's value, else its older form's; the name that answered.
  std::pair<std::string, std::optional<float>> get(const std::string& modern) const {
    if (auto it = p.find(modern); it != p.end()) return {modern, it->second};
    const std::string old = legacy_name(modern);
    if (!old.empty())
      if (auto it = p.find(old); it != p.end()) return {old, it->second};
    return {modern, std::nullopt};
  }
};

}  // namespace

std::vector<std::string> wanted_autopilot_params(const ParamContext& ctx) {
  std::vector<std::string> v = {gps_param(1, "TYPE"), gps_param(2, "TYPE"), gps_param(ctx.gps_id + 1, "DELAY_MS"),
                                "GPS_AUTO_SWITCH", "AHRS_EKF_TYPE", "EK3_SRC1_POSXY", "EK3_SRC1_VELXY", "EK3_SRC1_POSZ"};
  if (ctx.serial_baud) {
    for (int n = 0; n <= 7; ++n) {
      v.push_back("SERIAL" + std::to_string(n) + "_PROTOCOL");
      v.push_back("SERIAL" + std::to_string(n) + "_BAUD");
    }
  }
  return v;
}

std::vector<DoctorItem> check_autopilot_params(const std::map<std::string, float>& params, const ParamContext& ctx) {
  std::vector<DoctorItem> out;
  const Lookup p{params};
  const int ours = ctx.gps_id + 1, other = ctx.gps_id == 0 ? 2 : 1;
  const std::string gid = std::to_string(ctx.gps_id);

  {  // The GPS instance GPS_INPUT feeds must be of type 14, or the autopilot drops every message.
    const auto [name, type] = p.get(gps_param(ours, "TYPE"));
    const auto [other_name, other_type] = p.get(gps_param(other, "TYPE"));
    DoctorItem i{name};
    if (!type) {
      i.verdict = Verdict::kFail;
      i.detail = "not answered: cannot tell whether GPS_INPUT (gps_id " + gid + ") is taken";
      i.fix = "check that the autopilot runs ArduPilot and that the link carries PARAM_VALUE";
    } else if (std::lround(*type) == 14) {
      i.detail = "14 (MAVLink): GPS_INPUT with gps_id " + gid + " is taken";
    } else {
      i.verdict = Verdict::kFail;
      i.detail = value_text(*type) + " (" + gps_type_name(static_cast<int>(std::lround(*type))) + "): GPS_INPUT with gps_id " +
                 gid + " is dropped";
      i.fix = other_type && std::lround(*other_type) == 14
                  ? other_name + " is 14: run with --gps-id " + std::to_string(other - 1) + " (gps-id: " +
                        std::to_string(other - 1) + " in the config), or set " + name + " = 14"
                  : "set " + name + " = 14 (MAVLink) and reboot the autopilot";
    }
    out.push_back(i);
  }
  {  // EKF3 takes a GPS_INPUT fix as GPSn_DELAY_MS old; orthonav sends its prediction for the send time.
    const auto [name, delay] = p.get(gps_param(ours, "DELAY_MS"));
    DoctorItem i{name};
    if (!delay) {
      i.verdict = Verdict::kSkip;
      i.detail = "not answered";
    } else if (*delay > 150.0f) {
      i.verdict = Verdict::kWarn;
      i.detail = value_text(*delay) + " ms: the EKF shifts our fix back that far (" +
                 value_text(*delay * 0.025f) + " m at 25 m/s), but orthonav sends the position at the send time";
      i.fix = "set " + name + " = 100 (or less)";
    } else {
      i.detail = value_text(*delay) + " ms (orthonav sends the filter's prediction for the send time)";
    }
    out.push_back(i);
  }
  if (ctx.gps_id >= 1) {  // Ours is a second GPS: the autopilot must switch to it when the real one is lost.
    const auto [name, sw] = p.get("GPS_AUTO_SWITCH");
    DoctorItem i{name};
    const long s = sw ? std::lround(*sw) : -1;
    if (!sw) {
      i.verdict = Verdict::kWarn;
      i.detail = "not answered";
      i.fix = "set GPS_AUTO_SWITCH = 4 (the primary while it has a 3D fix, then ours)";
    } else if (s == 0) {
      i.verdict = Verdict::kFail;
      i.detail = "0: the autopilot never leaves GPS1, so GPS" + std::to_string(ours) + " (ours) is never used";
      i.fix = "set GPS_AUTO_SWITCH = 4 (use the primary while it has a 3D fix) or 1 (the best)";
    } else if (s == 2) {
      i.verdict = Verdict::kWarn;
      i.detail = "2 (blend): a jammed receiver is blended with ours";
      i.fix = "set GPS_AUTO_SWITCH = 4 (use the primary while it has a 3D fix)";
    } else {
      i.detail = value_text(*sw) + ": switches to ours when GPS1 is lost";
    }
    out.push_back(i);
  }
  {
    const auto [name, t] = p.get("AHRS_EKF_TYPE");
    DoctorItem i{name};
    if (t && std::lround(*t) == 3) {
      i.detail = "3 (EKF3)";
    } else {
      i.verdict = Verdict::kWarn;
      i.detail = t ? value_text(*t) + ": not EKF3, the EK3_SRC parameters below have no effect" : "not answered";
      i.fix = "set AHRS_EKF_TYPE = 3";
    }
    out.push_back(i);
  }
  struct Source {
    const char* name;
    int want;
    Verdict otherwise;
    const char* why;
  };
  for (const Source& s : {Source{"EK3_SRC1_POSXY", 3, Verdict::kFail, "horizontal position from GPS"},
                          Source{"EK3_SRC1_VELXY", 3, Verdict::kWarn, "horizontal velocity from GPS (orthonav sends it)"},
                          Source{"EK3_SRC1_POSZ", 1, Verdict::kWarn, "height from the barometer (orthonav's altitude is baro-derived)"}}) {
    const auto [name, v] = p.get(s.name);
    DoctorItem i{name};
    if (v && std::lround(*v) == s.want) {
      i.detail = std::to_string(s.want) + ": " + s.why;
    } else {
      i.verdict = s.otherwise;
      i.detail = v ? value_text(*v) + ", not " + std::to_string(s.want) + " (" + s.why + ")" : "not answered";
      i.fix = std::string("set ") + s.name + " = " + std::to_string(s.want);
    }
    out.push_back(i);
  }
  {  // The companion's UART: a MAVLink port on the autopilot at the baud rate we open.
    DoctorItem i{"SERIALn"};
    if (!ctx.serial_baud) {
      i.verdict = Verdict::kSkip;
      i.detail = "network link (SITL): no serial port to check";
    } else {
      const long want = *ctx.serial_baud / 1000;  // ArduPilot's SERIALn_BAUD code: 921 = 921600, 57 = 57600
      std::vector<std::string> mavlink_ports;
      std::optional<std::string> match;
      bool v1_match = false;
      for (int n = 0; n <= 7; ++n) {
        const std::string port = "SERIAL" + std::to_string(n);
        const auto proto = p.get(port + "_PROTOCOL").second;
        const auto baud = p.get(port + "_BAUD").second;
        if (!proto || (std::lround(*proto) != 1 && std::lround(*proto) != 2)) continue;
        const std::string desc = port + " MAVLink " + (std::lround(*proto) == 2 ? "2" : "1") + " at " +
                                 (baud ? value_text(*baud) : std::string("?"));
        mavlink_ports.push_back(desc);
        if (baud && std::lround(*baud) == want) {
          if (std::lround(*proto) == 2) match = desc;
          else v1_match = true;
        }
      }
      std::string list;
      for (const auto& m : mavlink_ports) list += (list.empty() ? "" : ", ") + m;
      if (match) {
        i.name = match->substr(0, match->find(' '));
        i.detail = *match + " (we open " + std::to_string(*ctx.serial_baud) + ")";
      } else if (v1_match) {
        i.verdict = Verdict::kWarn;
        i.detail = "the port at " + std::to_string(*ctx.serial_baud) + " speaks MAVLink 1 (" + list + ")";
        i.fix = "set SERIALn_PROTOCOL = 2 (MAVLink 2) on the companion's port";
      } else if (mavlink_ports.empty()) {
        i.verdict = Verdict::kFail;
        i.detail = "no SERIALn_PROTOCOL is MAVLink (or none answered)";
        i.fix = "set SERIALn_PROTOCOL = 2 and SERIALn_BAUD = " + std::to_string(want) + " on the companion's port";
      } else {
        i.verdict = Verdict::kFail;
        i.detail = "no MAVLink port at " + std::to_string(*ctx.serial_baud) + " baud: " + list;
        i.fix = "set SERIALn_BAUD = " + std::to_string(want) + " on the companion's port, or open it at its rate (--fc serial:DEV:BAUD)";
      }
    }
    out.push_back(i);
  }
  return out;
}

// --- the checklist ---

namespace {

struct LinkObservations {
  std::atomic<uint64_t> imu{0}, attitude{0}, baro{0}, altitude{0};
  std::mutex m;
  std::map<std::string, float> params;
  int best_gps_fix = -1;
  std::optional<geo::LatLon> fix_position;
  std::optional<double> autopilot_clock_offset_s;  // its SYSTEM_TIME unix time minus ours
};

double wall_unix_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::optional<int> serial_baud(const link::ConnectionSpec& spec) {
  if (spec.kind != link::ConnectionKind::kSerial) return std::nullopt;
  return spec.port;  // the baud rate, for a serial device
}

void check_link(const ServiceConfig& cfg, const DoctorOptions& o, DoctorReport& rep) {
  std::unique_ptr<link::Transport> transport;
  link::ConnectionSpec spec;
  try {
    spec = link::parse_connection(cfg.fc_connection);
    transport = link::make_transport(spec);
  } catch (const std::exception& e) {
    rep.items.push_back({"autopilot", Verdict::kFail, e.what(), "fix --fc (fc: in the config)"});
    return;
  }
  LinkObservations obs;
  fc::FcConfig fcc = cfg.fc;
  fcc.tlog_path.clear();  // the doctor's link is not the flight's recording
  fcc.streams.push_back({mavlink::SystemTime::kId, 1.0, static_cast<uint8_t>(MAV_DATA_STREAM_EXTRA3), 0});  // its UTC clock
  fc::FcCallbacks cb;
  cb.ingest.on_imu = [&](const fc::ImuSample&) { ++obs.imu; };
  cb.ingest.on_attitude = [&](const fc::AttitudeSample&) { ++obs.attitude; };
  cb.ingest.on_baro = [&](const fc::BaroSample&) { ++obs.baro; };
  cb.ingest.on_altitude = [&](const fc::AltitudeSample&) { ++obs.altitude; };
  cb.ingest.on_fix = [&](const fc::AutopilotFix& f) {
    std::lock_guard l(obs.m);
    if (f.msgid == mavlink::GpsRawInt::kId) obs.best_gps_fix = std::max(obs.best_gps_fix, static_cast<int>(f.gps_fix_type));
    if (f.msgid == mavlink::GpsRawInt::kId && f.gps_fix_type >= 3) obs.fix_position = geo::LatLon{f.lat_deg, f.lon_deg};
  };
  cb.on_autopilot_frame = [&](const mavlink::Frame& f, double) {
    if (auto pv = f.as<mavlink::ParamValue>()) {
      std::string name(pv->param_id.begin(), pv->param_id.end());
      name = name.substr(0, name.find('\0'));
      std::lock_guard l(obs.m);
      if (std::isfinite(pv->param_value)) obs.params[name] = pv->param_value;
    } else if (auto st = f.as<mavlink::SystemTime>()) {
      if (st->time_unix_usec > 0) {
        std::lock_guard l(obs.m);
        obs.autopilot_clock_offset_s = static_cast<double>(st->time_unix_usec) * 1e-6 - wall_unix_s();
      }
    }
  };
  // No GPS_INPUT ever: the doctor has no estimate, and the autopilot must not be fed one.
  fc::FcLink link(fcc, std::move(transport), cb, [](const fc::TimeSample&) { return std::optional<fc::GpsOutput>{}; },
                  [] { return fc::TelemetryValues{}; });
  link.start();
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  auto since = [&](clock::time_point t) { return std::chrono::duration<double>(clock::now() - t).count(); };
  while (!link.autopilot_alive() && since(t0) < o.link_timeout_s) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const auto ap = link.autopilot();
  if (!link.autopilot_alive() || !ap) {
    link.stop();
    rep.items.push_back({"autopilot", Verdict::kFail,
                         "no autopilot heartbeat on " + cfg.fc_connection + " in " + value_text(static_cast<float>(o.link_timeout_s)) + " s",
                         spec.kind == link::ConnectionKind::kSerial
                             ? "check the wiring (TX/RX crossed, common ground), the baud rate and SERIALn_PROTOCOL = 2 on that port"
                             : "check that the autopilot or SITL is running and serves that address"});
    return;
  }
  {
    DoctorItem i{"autopilot"};
    i.detail = std::string(ap->autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA ? "ArduPilot" : "autopilot type " + std::to_string(ap->autopilot)) +
               (ap->type == MAV_TYPE_FIXED_WING ? " fixed wing" : ", MAV_TYPE " + std::to_string(ap->type)) + ", sysid " +
               std::to_string(ap->sysid) + " compid " + std::to_string(ap->compid) + ", heartbeat after " +
               value_text(static_cast<float>(std::round(since(t0) * 10) / 10)) + " s";
    if (ap->autopilot != MAV_AUTOPILOT_ARDUPILOTMEGA) {
      i.verdict = Verdict::kWarn;
      i.fix = "orthonav is built and tested against ArduPilot's GPS_INPUT handling (GPSn_TYPE = 14)";
    } else if (ap->type != MAV_TYPE_FIXED_WING) {
      i.verdict = Verdict::kWarn;
      i.fix = "orthonav's motion model and keyframe policy are tuned for a fixed wing";
    }
    rep.items.push_back(i);
  }

  // Parameters: each unanswered request is sent again; an older firmware's names are asked for
  // only when the current ones get no answer.
  const ParamContext ctx{cfg.fc.gps.gps_id, serial_baud(spec)};
  std::set<std::string> wanted;
  for (const auto& n : wanted_autopilot_params(ctx)) wanted.insert(n);
  for (int round = 0; round < o.param_rounds; ++round) {
    std::vector<std::string> ask;
    {
      std::lock_guard l(obs.m);
      for (const auto& n : wanted)
        if (!obs.params.count(n)) ask.push_back(n);
    }
    if (ask.empty()) break;
    if (round == 1)
      for (const auto& n : ask)
        if (const auto old = legacy_name(n); !old.empty() && wanted.insert(old).second) ask.push_back(old);
    for (const auto& n : ask) link.request_param(n);
    const auto tr = clock::now();
    while (since(tr) < o.param_timeout_s) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      std::lock_guard l(obs.m);
      if (std::all_of(ask.begin(), ask.end(), [&](const std::string& n) { return obs.params.count(n) > 0; })) break;
    }
  }
  std::map<std::string, float> params;
  {
    std::lock_guard l(obs.m);
    params = obs.params;
  }
  for (auto& i : check_autopilot_params(params, ctx)) rep.items.push_back(std::move(i));

  // Sensor streams, measured after the stream requests have had the parameter rounds to take effect.
  const uint64_t imu0 = obs.imu, att0 = obs.attitude, baro0 = obs.baro, alt0 = obs.altitude;
  const auto tm = clock::now();
  std::this_thread::sleep_for(std::chrono::duration<double>(o.measure_s));
  const double dt = since(tm);
  const double imu_hz = static_cast<double>(obs.imu - imu0) / dt, att_hz = static_cast<double>(obs.attitude - att0) / dt,
               baro_hz = static_cast<double>(obs.baro - baro0 + obs.altitude - alt0) / dt;
  link.stop();
  {
    DoctorItem i{"sensor streams"};
    char buf[160];
    std::snprintf(buf, sizeof buf, "IMU %.0f Hz, attitude %.0f Hz, baro/altitude %.0f Hz", imu_hz, att_hz, baro_hz);
    i.detail = buf;
    if (imu_hz < 20 || att_hz < 5 || baro_hz < 0.5) {
      i.verdict = Verdict::kFail;
      i.fix = "the autopilot did not stream what was asked: check SET_MESSAGE_INTERVAL acks (orthonav run's status, "
              "fc.streams), or set SRn_RAW_SENS = 50, SRn_EXTRA1 = 50, SRn_EXTRA2 = 10 on the companion's port";
    } else if (imu_hz < 50 || att_hz < 20) {
      i.verdict = Verdict::kWarn;
      i.fix = "IMU below 50 Hz or attitude below 20 Hz: raise SRn_RAW_SENS / SRn_EXTRA1 or the port's baud rate";
    }
    rep.items.push_back(i);
  }
  {
    DoctorItem i{"start position"};
    std::lock_guard l(obs.m);
    if (obs.fix_position) {
      char buf[120];
      std::snprintf(buf, sizeof buf, "the autopilot's GPS has a 3D fix (%.6f, %.6f): run starts from it", obs.fix_position->lat_deg,
                    obs.fix_position->lon_deg);
      i.detail = buf;
    } else if (cfg.init) {
      char buf[80];
      std::snprintf(buf, sizeof buf, "--init %.6f, %.6f", cfg.init->lat_deg, cfg.init->lon_deg);  // not 3 digits
      i.detail = buf;
    } else {
      i.verdict = Verdict::kWarn;
      i.detail = obs.best_gps_fix < 0 ? "no GPS_RAW_INT from the autopilot" : "the autopilot's GPS has no 3D fix (fix type " +
                                                                               std::to_string(obs.best_gps_fix) + ")";
      i.fix = "take off with a GPS fix, or give --init LAT,LON,ALT (or an operator hint) before GPS is lost";
    }
    rep.items.push_back(i);
  }
  {
    DoctorItem i{"clock"};
    const std::time_t now = std::time(nullptr);
    std::tm utc{};
    gmtime_r(&now, &utc);
    std::lock_guard l(obs.m);
    if (utc.tm_year + 1900 < 2025) {
      i.verdict = Verdict::kFail;
      i.detail = "the system clock says " + std::to_string(utc.tm_year + 1900) + ": GPS_INPUT's GPS week and time would be wrong";
      i.fix = "set the clock (timedatectl set-time, or chrony/NTP before the flight; the Jetson has no RTC battery by default)";
    } else if (obs.autopilot_clock_offset_s && std::fabs(*obs.autopilot_clock_offset_s) > 2.0) {
      i.verdict = Verdict::kWarn;
      i.detail = "the autopilot's clock (SYSTEM_TIME) differs from ours by " + value_text(static_cast<float>(*obs.autopilot_clock_offset_s)) + " s";
      i.fix = "set the companion's clock from the autopilot's GPS time or NTP; GPS_INPUT carries our clock's GPS time";
    } else {
      i.detail = obs.autopilot_clock_offset_s ? "within " + value_text(static_cast<float>(std::ceil(std::fabs(*obs.autopilot_clock_offset_s) * 10) / 10)) +
                                                    " s of the autopilot's SYSTEM_TIME"
                                              : "set (the autopilot sent no UTC time to compare with)";
    }
    rep.items.push_back(i);
  }
}

void check_camera(const ServiceConfig& cfg, const DoctorOptions& o, std::future<camera::CameraCheck>* measured,
                  const std::string& setup_error, DoctorReport& rep) {
  DoctorItem i{"camera"};
  if (!setup_error.empty()) {
    i.verdict = Verdict::kFail;
    i.detail = setup_error;
    i.fix = "give --camera SRC and a --camera-config calibrated at the streaming size (OpenCV calibration YAML; "
            "the layout: /usr/share/orthonav/cameras/)";
  } else if (cfg.imu_only) {
    i.verdict = Verdict::kSkip;
    i.detail = "--estimator dr: no camera used";
  } else if (cfg.camera.empty()) {
    i.verdict = Verdict::kWarn;
    i.detail = "no camera: the filter runs on IMU, attitude and baro only and drifts without bound";
    i.fix = "give --camera (e.g. v4l2:/dev/video0, or gst:... on the Jetson)";
  } else if (cfg.camera.starts_with("render:")) {
    const std::string path = cfg.camera.substr(7, cfg.camera.find(',') - 7);
    if (fs::exists(path)) {
      i.detail = "simulator camera: frames rendered from " + path + " at the simulator's true pose";
    } else {
      i.verdict = Verdict::kFail;
      i.detail = "render imagery " + path + " does not exist";
      i.fix = "give the imagery the simulator's camera renders";
    }
  } else if (measured) {
    camera::CameraConfig cc;
    try {
      cc = cfg.camera_config.empty() ? camera::default_camera_config() : camera::load_camera_config(cfg.camera_config);
    } catch (const std::exception& e) {
      rep.items.push_back({"camera", Verdict::kFail, e.what(), "fix the camera config file"});
      return;
    }
    const camera::CameraCheck c = measured->get();
    char buf[200];
    if (c.frames == 0) {
      i.verdict = Verdict::kFail;
      i.detail = c.source + ": " + (c.error.empty() ? "no frame in " + value_text(static_cast<float>(o.measure_s)) + " s" : c.error);
      i.fix = "check the camera's cable and driver (orthonav camera check SRC shows what it delivers)";
    } else {
      std::snprintf(buf, sizeof buf, "%s: %zu frames, %.1f Hz, %dx%d, %.0f corners/Mpx", c.source.c_str(), c.frames,
                    c.rate_hz.value_or(0.0), c.size.width, c.size.height, c.keypoints_per_megapixel);
      i.detail = buf;
      if (c.size.width != cc.model.width_px || c.size.height != cc.model.height_px) {
        i.verdict = Verdict::kFail;
        i.fix = "the camera config is for " + std::to_string(cc.model.width_px) + "x" + std::to_string(cc.model.height_px) +
                ": calibrate at the streaming size, or make the source deliver that size";
      } else if (!c.rate_hz || *c.rate_hz < 0.8 * cc.rate_hz) {
        i.verdict = *c.rate_hz < 1.0 ? Verdict::kFail : Verdict::kWarn;
        i.fix = "the pipeline takes " + value_text(static_cast<float>(cc.rate_hz)) +
                " Hz: check exposure (long exposures cap the rate), USB bandwidth and the source's frame rate";
      } else if (c.keypoints_per_megapixel < 50) {
        i.verdict = Verdict::kWarn;
        i.fix = "almost no texture in the frames: lens cap, focus or exposure?";
      }
    }
  }
  rep.items.push_back(i);
}

// Points every `step_m` along the polyline, and beside it at +-offset_m.
std::vector<std::pair<geo::LatLon, bool>> route_points(const std::vector<geo::LatLon>& line, double step_m, double offset_m) {
  std::vector<std::pair<geo::LatLon, bool>> pts;  // (point, on the centreline)
  for (std::size_t k = 1; k < line.size(); ++k) {
    const double len = geo::distance_m(line[k - 1], line[k]);
    const double brg = geo::bearing_deg(line[k - 1], line[k]);
    for (double d = 0; d < len || (k + 1 == line.size() && d <= len); d += step_m) {
      const geo::LatLon c = geo::destination(line[k - 1], brg, std::min(d, len));
      pts.push_back({c, true});
      if (offset_m > 0) {
        pts.push_back({geo::destination(c, brg + 90.0, offset_m), false});
        pts.push_back({geo::destination(c, brg - 90.0, offset_m), false});
      }
      if (d >= len) break;
    }
  }
  if (line.size() == 1) pts.push_back({line[0], true});
  return pts;
}

double route_length_km(const std::vector<geo::LatLon>& line) {
  double m = 0;
  for (std::size_t k = 1; k < line.size(); ++k) m += geo::distance_m(line[k - 1], line[k]);
  return m / 1000.0;
}

double mem_available_mb() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  double kb = 0;
  while (in >> key >> kb) {
    if (key == "MemAvailable:") return kb / 1024.0;
    in.ignore(256, '\n');
  }
  return -1;
}

void check_map_and_terrain(const ServiceConfig& cfg, DoctorReport& rep) {
  if (cfg.imu_only) {
    rep.items.push_back({"map", Verdict::kSkip, "--estimator dr: no map used", ""});
    return;
  }
  MissionCorridor corridor;
  try {
    corridor = mission_corridor(cfg);
  } catch (const std::exception& e) {
    // An unreadable store is the map item's failure; an unreadable plan is its own.
    if (!cfg.plan.empty())
      rep.items.push_back({"flight plan", Verdict::kFail, e.what(), "give a readable plan (.plan, .waypoints, .kml, .gpx, .csv)"});
  }
  if (cfg.map.empty()) {
    rep.items.push_back({"map", Verdict::kWarn, "no map: no absolute fixes, so the position drifts without bound",
                         "orthonav maps fetch --plan PLAN --out mission.mbtiles, then --map mission.mbtiles"});
  } else {
    try {
      auto map = open_mission_map(cfg);  // opens and preloads exactly as run does
      const auto st = map->stats();
      DoctorItem i{"map"};
      char buf[240];
      if (corridor.polyline.empty()) {
        i.verdict = Verdict::kWarn;
        i.detail = map->description() + ": no corridor to check";
        i.fix = "give --plan (the flight plan): its corridor is preloaded into RAM and checked for holes";
      } else {
        int centre = 0, centre_missing = 0, side = 0, side_missing = 0;
        std::optional<geo::LatLon> first_hole;
        for (const auto& [pt, on_line] : route_points(corridor.polyline, 100.0, std::min(500.0, corridor.buffer_m))) {
          const bool ok = map->has_imagery_at(pt);
          (on_line ? centre : side)++;
          if (!ok) {
            (on_line ? centre_missing : side_missing)++;
            if (on_line && !first_hole) first_hole = pt;
          }
        }
        const double mb = static_cast<double>(st.preloaded_bytes) / 1e6, avail = mem_available_mb();
        std::snprintf(buf, sizeof buf, "%s: route %.1f km (%s), %.2f m/px; corridor +/-%.0f m preloaded: %zu tiles, %.0f MB",
                      map->description().c_str(), route_length_km(corridor.polyline), corridor.from.c_str(),
                      map->native_gsd_m(), corridor.buffer_m, static_cast<std::size_t>(st.preloaded_tiles), mb);
        i.detail = buf;
        if (centre_missing > 0) {
          i.verdict = Verdict::kFail;
          std::snprintf(buf, sizeof buf, "; %d of %d points along the route have no imagery, the first at %.6f, %.6f",
                        centre_missing, centre, first_hole->lat_deg, first_hole->lon_deg);
          i.detail += buf;
          i.fix = "download the corridor: orthonav maps fetch --plan PLAN --out STORE, then orthonav maps verify STORE";
        } else if (side_missing > 0) {
          i.verdict = Verdict::kWarn;
          std::snprintf(buf, sizeof buf, "; %d of %d points 500 m beside the route have no imagery", side_missing, side);
          i.detail += buf;
          i.fix = "widen the downloaded corridor (maps fetch --buffer-m) so re-localization can search beside the route";
        } else if (avail > 0 && mb > 0.5 * avail) {
          i.verdict = Verdict::kWarn;
          std::snprintf(buf, sizeof buf, "; the preload takes %.0f of %.0f MB available", mb, avail);
          i.detail += buf;
          i.fix = "narrow --preload-buffer-m or raise --preload-min-gsd-m";
        } else if (map->native_gsd_m() > 0.5 + 1e-9) {
          i.verdict = Verdict::kWarn;
          i.fix = "the requirement is imagery of 0.5 m/px or finer (M2)";
        }
      }
      rep.items.push_back(i);
    } catch (const std::exception& e) {
      rep.items.push_back({"map", Verdict::kFail, e.what(), "give an .mbtiles store (orthonav maps fetch/import) or a GDAL raster"});
    }
  }
  DoctorItem t{"terrain"};
  if (cfg.dem.empty()) {
    t.detail = "flat ground at " + value_text(static_cast<float>(cfg.ground_elevation_m)) + " m MSL (no DEM)";
  } else {
    try {
      const auto dem = maps::Dem::open(cfg.dem);
      int n = 0, missing = 0;
      double lo = 1e9, hi = -1e9;
      for (const auto& [pt, on_line] : route_points(corridor.polyline, 100.0, 0.0)) {
        ++n;
        if (const auto h = dem.elevation_m(pt)) lo = std::min(lo, *h), hi = std::max(hi, *h);
        else ++missing;
      }
      char buf[200];
      if (n == 0) {
        t.verdict = Verdict::kWarn;
        t.detail = dem.description() + ": no corridor to check it against";
        t.fix = "give --plan";
      } else if (missing > 0) {
        t.verdict = Verdict::kFail;
        std::snprintf(buf, sizeof buf, "%s: no height at %d of %d points along the route", dem.description().c_str(), missing, n);
        t.detail = buf;
        t.fix = "a DEM that covers the whole corridor (SRTM / Copernicus tiles merged with gdalbuildvrt)";
      } else {
        std::snprintf(buf, sizeof buf, "%s: %.0f-%.0f m along the route", dem.description().c_str(), lo, hi);
        t.detail = buf;
      }
    } catch (const std::exception& e) {
      t.verdict = Verdict::kFail;
      t.detail = e.what();
      t.fix = "give a readable DEM (any GDAL raster of heights)";
    }
  }
  rep.items.push_back(t);
}

void check_disk(const ServiceConfig& cfg, const DoctorOptions& o, DoctorReport& rep) {
  std::vector<std::pair<std::string, std::string>> dirs;  // (what, folder)
  if (!cfg.state_file.empty()) dirs.push_back({"state file", fs::path(cfg.state_file).parent_path().string()});
  if (!cfg.record_dir.empty()) dirs.push_back({"recording", fs::path(cfg.record_dir).parent_path().string()});
  if (!cfg.fc.tlog_path.empty()) dirs.push_back({"tlog", fs::path(cfg.fc.tlog_path).parent_path().string()});
  if (dirs.empty()) dirs.push_back({"working folder", "."});
  for (auto& [what, dir] : dirs) {
    if (dir.empty()) dir = ".";
    DoctorItem i{"disk (" + what + ")"};
    struct statvfs sv {};
    if (::statvfs(dir.c_str(), &sv) != 0) {
      i.verdict = Verdict::kFail;
      i.detail = dir + " does not exist";
      i.fix = "create it (the package's unit has StateDirectory=orthonav for /var/lib/orthonav)";
    } else {
      const double free_mb = static_cast<double>(sv.f_bavail) * static_cast<double>(sv.f_frsize) / 1048576.0;
      i.detail = value_text(static_cast<float>(std::round(free_mb))) + " MB free in " + dir;
      if (free_mb < o.min_free_disk_mb / 10) i.verdict = Verdict::kFail;
      else if (free_mb < o.min_free_disk_mb) i.verdict = Verdict::kWarn;
      if (i.verdict != Verdict::kPass) i.fix = "free space: a 3000-frame recording takes about 1 GB, the state file 1 kB";
    }
    rep.items.push_back(i);
  }
}

void check_state_file(const ServiceConfig& cfg, DoctorReport& rep) {
  DoctorItem i{"state file"};
  if (cfg.state_file.empty()) {
    i.verdict = Verdict::kWarn;
    i.detail = "none: a companion reboot in flight starts navigation from scratch";
    i.fix = "state-file: /var/lib/orthonav/state.json (the packaged config has it)";
    rep.items.push_back(i);
    return;
  }
  const fs::path dir = fs::path(cfg.state_file).parent_path().empty() ? fs::path(".") : fs::path(cfg.state_file).parent_path();
  const fs::path probe = dir / (".orthonav_doctor_" + std::to_string(::getpid()));
  {
    std::ofstream f(probe);
    f << "probe\n";
    if (!f.good()) {
      i.verdict = Verdict::kFail;
      i.detail = "cannot write in " + dir.string();
      i.fix = "make the folder writable by the service's user";
      rep.items.push_back(i);
      return;
    }
  }
  std::error_code ec;
  fs::remove(probe, ec);
  if (!fs::exists(cfg.state_file)) {
    i.detail = cfg.state_file + ": writable, no saved state (a fresh start)";
  } else {
    const auto r = load_state(cfg.state_file, unix_now_s(), cfg.state_max_age_s);
    if (const auto* s = std::get_if<SavedState>(&r)) {
      i.verdict = Verdict::kWarn;
      i.detail = cfg.state_file + ": a saved state from " + value_text(static_cast<float>(std::round(unix_now_s() - s->wall_time_unix_s))) +
                 " s ago would be resumed if the autopilot has no GPS fix";
      i.fix = "on the ground before a new flight: remove it (a GPS fix at start-up takes precedence anyway)";
    } else {
      i.detail = cfg.state_file + ": writable; the old state there will be refused (" + std::get<StateRefused>(r).reason + ")";
    }
  }
  rep.items.push_back(i);
}

void check_api(const ServiceConfig& cfg, DoctorReport& rep) {
  DoctorItem i{"HTTP API"};
  if (cfg.api_port < 0) {
    i.verdict = Verdict::kSkip;
    i.detail = "off (api-port -1)";
  } else {
    try {
      api::ApiConfig ac;
      ac.bind = cfg.api_bind;
      ac.port = cfg.api_port;
      ac.token = cfg.api_token;
      api::HttpApi probe(ac, {});  // binds exactly as run will, then lets go
      i.detail = cfg.api_bind + ":" + std::to_string(cfg.api_port) + " free" + (cfg.api_token.empty() ? "" : ", token set");
    } catch (const std::exception& e) {
      i.verdict = Verdict::kFail;
      i.detail = e.what();
      i.fix = "another program (a running orthonav?) holds the port: stop it or set api-port; a non-local api-bind needs api-token";
    }
  }
  rep.items.push_back(i);
}

void check_thermal(const ServiceConfig& cfg, DoctorReport& rep) {
  DoctorItem i{"thermal"};
  if (cfg.thermal_source == "none") {
    i.verdict = Verdict::kWarn;
    i.detail = "no temperatures: the thermal policy (S4) is off";
    i.fix = "thermal-source: sysfs (or tegrastats on a Jetson)";
    rep.items.push_back(i);
    return;
  }
  std::mutex m;
  std::condition_variable cv;
  std::optional<ThermalReading> first;
  try {
    ThermalMonitor mon(cfg.thermal_source, [&](const ThermalReading& r) {
      std::lock_guard l(m);
      if (!first) first = r;
      cv.notify_one();
    });
    mon.start();
    {
      std::unique_lock l(m);
      cv.wait_for(l, std::chrono::seconds(3), [&] { return first.has_value(); });
    }
    mon.stop();
  } catch (const std::exception& e) {
    rep.items.push_back({"thermal", Verdict::kFail, e.what(), "thermal-source: sysfs[:DIR], tegrastats[:COMMAND] or none"});
    return;
  }
  const auto hottest = first ? first->hottest() : std::nullopt;
  if (!hottest) {
    i.verdict = Verdict::kWarn;
    i.detail = cfg.thermal_source + ": no temperature readable" +
               (first && first->rejected ? " (" + std::to_string(first->rejected) + " zones unreadable or ignored)" : "");
    i.fix = "on the Jetson: thermal-source: sysfs:/sys/class/thermal or tegrastats; without temperatures nothing throttles";
  } else {
    const ThermalPolicy policy;
    i.detail = std::to_string(first->zones.size()) + (first->zones.size() == 1 ? " zone" : " zones") + ", hottest " + hottest->name + " " +
               value_text(static_cast<float>(hottest->temp_c)) + " C (" + to_string(policy.band(hottest->temp_c)) + ")";
    if (policy.band(hottest->temp_c) == ThermalLevel::kCritical) {
      i.verdict = Verdict::kFail;
      i.fix = "over 80 C on the ground: map matching would be off; check the fan and the airflow";
    } else if (policy.band(hottest->temp_c) != ThermalLevel::kNormal) {
      i.verdict = Verdict::kWarn;
      i.fix = "already throttling on the ground: check cooling before flying";
    }
  }
  rep.items.push_back(i);
}

}  // namespace

DoctorReport run_doctor(const ServiceConfig& cfg, const DoctorOptions& o) {
  DoctorReport rep;
  if (!o.config_file.empty()) rep.items.push_back({"config", Verdict::kPass, o.config_file + ": read", ""});
  // The camera is measured while the link is checked: both take a few seconds.
  std::future<camera::CameraCheck> camera_measured;
  std::unique_ptr<camera::FrameSource> source;
  std::string camera_error;
  const bool measure_camera = !cfg.imu_only && !cfg.camera.empty() && !cfg.camera.starts_with("render:");
  if (measure_camera) {
    try {
      camera::SourceOptions so;
      if (!cfg.camera_config.empty()) so.config = camera::load_camera_config(cfg.camera_config);
      so.clock = [] { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); };
      source = camera::make_frame_source(cfg.camera, so);
      camera_measured = std::async(std::launch::async, [&source, so, &o] { return camera::measure_camera(*source, so.clock, o.measure_s); });
    } catch (const std::exception& e) {
      camera_error = e.what();
    }
  }
  check_link(cfg, o, rep);
  check_camera(cfg, o, camera_measured.valid() ? &camera_measured : nullptr, camera_error, rep);
  check_map_and_terrain(cfg, rep);
  check_disk(cfg, o, rep);
  check_state_file(cfg, rep);
  check_api(cfg, rep);
  check_thermal(cfg, rep);
  return rep;
}

}  // namespace orthonav::service
