// `orthonav run` (the live service against an autopilot) and `orthonav mavlink dump` (decode a
// raw capture, a .tlog or a live connection to JSON lines).
#include <spdlog/async.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <thread>

#include "commands.hpp"
#include "config/config_file.hpp"
#include "config/sensor_file.hpp"
#include "fc/clock.hpp"
#include "link/connection.hpp"
#include "link/link.hpp"
#include "mavlink/json_codec.hpp"
#include "mavlink/parser.hpp"
#include "mavlink/signing.hpp"
#include "mavlink/tlog_reader.hpp"
#include "service/doctor.hpp"
#include "service/service.hpp"

namespace fs = std::filesystem;

namespace orthonav::app {

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }

void install_signal_handlers() {
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::signal(SIGPIPE, SIG_IGN);  // a vanished stdout reader must not kill the flight service
}

// Logs go to stderr through a background thread that overwrites the oldest line rather than block:
// a stalled terminal or journal can never hold up the link threads. stdout stays machine-readable.
void use_nonblocking_stderr_logging() {
  const auto level = spdlog::default_logger()->level();
  spdlog::init_thread_pool(8192, 1);
  auto sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  auto logger = std::make_shared<spdlog::async_logger>("orthonav", sink, spdlog::thread_pool(),
                                                       spdlog::async_overflow_policy::overrun_oldest);
  logger->set_level(level);
  logger->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  spdlog::set_default_logger(logger);
}

service::InitPosition parse_init(const std::string& text) {
  std::stringstream ss(text);
  std::string part;
  std::vector<double> v;
  try {
    while (std::getline(ss, part, ',')) {
      std::size_t used = 0;
      v.push_back(std::stod(part, &used));
      if (used != part.size()) throw std::invalid_argument("junk");
    }
  } catch (const std::exception&) {
    v.clear();
  }
  if (v.size() != 3 || !(std::fabs(v[0]) <= 90.0) || !(std::fabs(v[1]) <= 180.0) || !(v[2] > -500.0 && v[2] < 20000.0))
    throw CLI::ValidationError("--init", "'" + text + "' is not LAT,LON,ALT_MSL (degrees, degrees, metres above sea level)");
  return {v[0], v[1], v[2]};
}

std::optional<mavlink::SigningKey> signing_key(const std::string& hex, const std::string& passphrase) {
  if (!hex.empty()) return mavlink::SigningKey::from_hex(hex);
  if (!passphrase.empty()) return mavlink::SigningKey::from_passphrase(passphrase);
  return std::nullopt;
}

struct DumpCounts {
  uint64_t messages = 0;
  uint64_t bad_signature = 0;
};

void print_frame(const mavlink::Frame& f, std::optional<uint64_t> t_us, mavlink::SignatureVerifier* verifier,
                 DumpCounts& counts) {
  auto j = mavlink::frame_to_json(f, t_us);
  if (verifier && f.is_signed) {
    const bool ok = verifier->check(f) == mavlink::SignatureCheck::kOk;
    if (!ok) ++counts.bad_signature;
    j["signature_ok"] = ok;
  }
  std::cout << mavlink::dump_line(j) << '\n';
  ++counts.messages;
}

template <class C>
void print_summary(const char* what, const C& c, const DumpCounts& d) {
  std::cerr << "dump: " << d.messages << " messages from " << what << "; skipped: " << c.garbage_bytes
            << " garbage bytes, " << c.bad_crc << " bad CRC, " << c.unknown_msgid << " unknown message id, "
            << c.bad_length << " bad length, " << c.bad_incompat << " unsupported incompat flags";
  if (d.bad_signature) std::cerr << ", " << d.bad_signature << " bad signatures";
  std::cerr << "\n";
}

struct DumpOptions {
  std::string input;
  std::string format = "auto";
  uint64_t count = 0;
  double duration_s = 0.0;
  std::string key_hex, passphrase;
};

int dump_file(const DumpOptions& o, mavlink::SignatureVerifier* verifier) {
  std::ifstream in(o.input, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read '" + o.input + "'");
  const bool tlog = o.format == "tlog" || (o.format == "auto" && fs::path(o.input).extension() == ".tlog");
  DumpCounts d;
  std::vector<char> buf(1 << 16);
  mavlink::Parser parser;
  mavlink::TlogReader reader;
  bool done = false;
  while (!done && in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const auto n = static_cast<std::size_t>(in.gcount());
    if (n == 0) break;
    const std::span<const uint8_t> bytes(reinterpret_cast<const uint8_t*>(buf.data()), n);
    if (tlog) {
      reader.push(bytes, [&](uint64_t t_us, const mavlink::Frame& f) {
        if (done) return;
        print_frame(f, t_us, verifier, d);
        done = o.count && d.messages >= o.count;
      });
    } else {
      parser.push(bytes, [&](const mavlink::Frame& f) {
        if (done) return;
        print_frame(f, std::nullopt, verifier, d);
        done = o.count && d.messages >= o.count;
      });
    }
  }
  // Frames queued behind a false start at the very end of the file come out here.
  if (tlog) {
    reader.finish([&](uint64_t t_us, const mavlink::Frame& f) {
      if (!(o.count && d.messages >= o.count)) print_frame(f, t_us, verifier, d);
    });
  } else {
    parser.flush([&](const mavlink::Frame& f) {
      if (!(o.count && d.messages >= o.count)) print_frame(f, std::nullopt, verifier, d);
    });
  }
  std::cout.flush();
  if (tlog) print_summary(o.input.c_str(), reader.counters(), d);
  else print_summary(o.input.c_str(), parser.counters(), d);
  return 0;
}

int dump_live(const DumpOptions& o, mavlink::SignatureVerifier* verifier) {
  const auto spec = link::parse_connection(o.input);
  install_signal_handlers();
  use_nonblocking_stderr_logging();
  DumpCounts d;
  mavlink::Parser parser;
  std::atomic<bool> enough{false};
  std::mutex out_mutex;
  std::chrono::steady_clock::time_point last_bytes{};
  link::LinkOptions lo;
  lo.name = "dump";
  link::Link lk(link::make_transport(spec), lo, [&](std::span<const uint8_t> b, auto arrival) {
    last_bytes = arrival;
    const auto t_us = static_cast<uint64_t>(std::max<int64_t>(fc::to_unix_us(std::chrono::system_clock::now()), 0));
    std::lock_guard l(out_mutex);
    parser.push(b, [&](const mavlink::Frame& f) {
      if (enough.load()) return;
      print_frame(f, t_us, verifier, d);
      if (o.count && d.messages >= o.count) enough.store(true);
    });
    std::cout.flush();
  }, {}, [&](std::chrono::steady_clock::time_point now) {
    // Quiet for 200 ms: frames waiting behind a false start come out now.
    if (now - last_bytes < std::chrono::milliseconds(200)) return;
    const auto t_us = static_cast<uint64_t>(std::max<int64_t>(fc::to_unix_us(std::chrono::system_clock::now()), 0));
    std::lock_guard l(out_mutex);
    if (parser.buffered() == 0) return;
    parser.flush([&](const mavlink::Frame& f) {
      if (!enough.load()) print_frame(f, t_us, verifier, d);
    });
    std::cout.flush();
  });
  lk.start();
  const auto t0 = std::chrono::steady_clock::now();
  while (!g_stop.load() && !enough.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (o.duration_s > 0 && std::chrono::steady_clock::now() - t0 >= std::chrono::duration<double>(o.duration_s)) break;
  }
  lk.stop();
  std::lock_guard l(out_mutex);
  print_summary(o.input.c_str(), parser.counters(), d);
  spdlog::shutdown();
  return 0;
}

// Every option of `orthonav run`, registered on `run` and on `doctor` (which checks the same set-up).
struct RunOptions {
  service::ServiceConfig cfg;
  std::string init, key_hex, passphrase, estimator = "full", config_file, sensors;
  bool no_streams = false;
  int sysid = 0, compid = 191, ap_sysid = 0, gps_id = 0, link_id = 0, rt = 10;
  std::optional<config::AppliedConfig> applied;

  // The service's configuration from the command line and --config (the command line wins).
  service::ServiceConfig build(CLI::App& cmd) {
    if (!config_file.empty()) applied = config::apply_config_file(cmd, config_file, {"config", "help"});
    if (cfg.fc_connection.empty())
      throw std::invalid_argument("no autopilot connection: give --fc (e.g. serial:/dev/ttyTHS1:921600) or 'fc:' in --config");
    service::ServiceConfig c = cfg;
    c.imu_only = estimator == "dr";
    if (!init.empty()) c.init = parse_init(init);
    if (!sensors.empty()) c.sensors = config::load_sensor_datasheet(sensors);
    c.fc.sysid = static_cast<uint8_t>(sysid);
    c.fc.compid = static_cast<uint8_t>(compid);
    c.fc.autopilot_sysid = static_cast<uint8_t>(ap_sysid);
    c.fc.gps.gps_id = static_cast<uint8_t>(gps_id);
    c.fc.gps.realtime_priority = rt;
    c.fc.request_streams = !no_streams;
    c.fc.signing_key = signing_key(key_hex, passphrase);
    c.fc.signing_link_id = static_cast<uint8_t>(link_id);
    link::parse_connection(c.fc_connection);  // fail before anything starts, with the accepted forms
    return c;
  }
  void log_applied() const {
    if (applied)
      spdlog::info("config {}: {} options applied{}", config_file, applied->applied.size(),
                   applied->overridden.empty()
                       ? std::string()
                       : fmt::format(", {} given on the command line instead", applied->overridden.size()));
  }
};

std::shared_ptr<RunOptions> add_run_options(CLI::App* cmd) {
  auto o = std::make_shared<RunOptions>();
  cmd->add_option("--fc", o->cfg.fc_connection,
                  "autopilot connection: serial:/dev/ttyTHS1:921600, udp://0.0.0.0:14550 (listen), "
                  "udpout://HOST:PORT, tcp://127.0.0.1:5760 (SITL); required, here or in --config");
  cmd->add_option("--init", o->init, "start position LAT,LON,ALT_MSL when the autopilot has no GPS fix");
  cmd->add_option("--init-sigma-m", o->cfg.init_sigma_m, "1-sigma horizontal accuracy of --init")
      ->default_val(10.0)->check(CLI::Range(1.0, 5000.0));
  cmd->add_option("--camera", o->cfg.camera,
                  "nav camera: v4l2:/dev/videoN[:WxH[@FPS]], gst:PIPELINE (ending in appsink), dataset:DIR, "
                  "render:IMAGERY[,season=S][,change=C][,misreg=M][,offset=O][,mount=R/P/Y][,seed=N] (SITL: rendered at the simulator's true pose; change: geometric change 0..3, misreg/offset: the map misregistered against the rendered world, m; mount: the camera mounted off the IMU by roll/pitch/yaw deg, within 5)");
  cmd->add_option("--camera-config", o->cfg.camera_config,
                  "camera YAML (OpenCV calibration keys, camera_to_body_rpy_deg, latency_s, time_offset_s, rate_hz); "
                  "default: the simulator's 960x720 60 deg camera");
  cmd->add_option("--sensors", o->sensors,
                  "sensor datasheet YAML the filter assumes (IMU noise and biases, AHRS attitude and heading bias, baro); "
                  "default: data/sensors/mems_default.yaml's values")
      ->check(CLI::ExistingFile);
  cmd->add_option("--map", o->cfg.map, "imagery to match against: an .mbtiles store (orthonav maps fetch/import) or any GDAL raster");
  cmd->add_option("--plan", o->cfg.plan, "flight plan whose corridor is preloaded into RAM (default: the store's own corridor)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--preload-buffer-m", o->cfg.preload_buffer_m, "corridor half-width preloaded")->default_val(2000.0);
  cmd->add_option("--preload-min-gsd-m", o->cfg.preload_min_gsd_m,
                  "finest map resolution preloaded (the matcher's fine window is ~ frame footprint / 400; lower for low flights)")
      ->default_val(1.0);
  cmd->add_option("--state-file", o->cfg.state_file,
                  "restart recovery: the navigation state is saved here once a second and resumed from after a crash "
                  "or reboot (e.g. /var/lib/orthonav/state.json)");
  cmd->add_option("--state-max-age-s", o->cfg.state_max_age_s, "an older saved state is refused")->default_val(600.0);
  cmd->add_option("--failsafe-after-s", o->cfg.failsafe_after_s,
                  "no valid estimate this long: FAILSAFE (GPS_INPUT withheld until 3 s of valid estimate)")
      ->default_val(10.0)->check(CLI::Range(1.0, 600.0));
  cmd->add_option("--api-bind", o->cfg.api_bind, "address of the local HTTP API (another than loopback needs --api-token)")
      ->default_val("127.0.0.1");
  cmd->add_option("--api-port", o->cfg.api_port, "port of the HTTP API (/status, /metrics, /hint, /openapi.json); -1: none")
      ->default_val(8000);
  cmd->add_option("--api-token", o->cfg.api_token, "bearer token every API request must carry");
  cmd->add_option("--ai-camera-config", o->cfg.ai_camera_config,
                  "the gimballed AI camera's intrinsics (camera YAML) for POST /localize with camera \"ai\"")
      ->check(CLI::ExistingFile);
  cmd->add_option("--thermal-source", o->cfg.thermal_source,
                  "temperatures for the thermal policy (S4), read once a second: sysfs[:DIR], tegrastats[:COMMAND] "
                  "(Jetson: 'tegrastats --interval 1000'), none")
      ->default_val("sysfs:/sys/class/thermal");
  cmd->add_option("--debug-hang-nav-after-s", o->cfg.debug_hang_nav_after_s,
                  "fault injection: the navigation thread stops working after this long (to check a systemd watchdog "
                  "restarts the service); never in flight")
      ->group("Fault injection");
  cmd->add_option("--map-cache-mb", o->cfg.map_cache_mb, "decoded map tiles kept beyond the corridor")->default_val(256);
  cmd->add_option("--dem", o->cfg.dem, "terrain heights (GDAL raster); default flat --ground-elevation-m");
  cmd->add_option("--ground-elevation-m", o->cfg.ground_elevation_m, "flat ground height (MSL) when there is no DEM")
      ->default_val(0.0)->check(CLI::Range(-500.0, 9000.0));
  cmd->add_option("--estimator", o->estimator, "full: camera + map + filter; dr: the same filter on IMU, attitude and "
                                             "baro only (baseline)")
      ->default_val("full")->check(CLI::IsMember({"full", "dr"}));
  cmd->add_option("--record", o->cfg.record_dir, "write the run as a replay dataset to this folder");
  cmd->add_option("--gps-rate-hz", o->cfg.fc.gps.rate_hz, "GPS_INPUT rate")->default_val(10.0)->check(CLI::Range(5.0, 10.0));
  cmd->add_option("--gps-id", o->gps_id, "GPS_INPUT gps_id: zero-based instance whose GPSn_TYPE is 14")
      ->default_val(0)->check(CLI::Range(0, 255));
  cmd->add_option("--sysid", o->sysid, "our MAVLink system id (0: the autopilot's)")->default_val(0)->check(CLI::Range(0, 255));
  cmd->add_option("--compid", o->compid, "our component id (191 = onboard computer)")->default_val(191)->check(CLI::Range(1, 255));
  cmd->add_option("--autopilot-sysid", o->ap_sysid, "only talk to this autopilot (0: the first heard)")
      ->default_val(0)->check(CLI::Range(0, 255));
  cmd->add_option("--autopilot-timeout-s", o->cfg.fc.autopilot_timeout_s, "declare the autopilot lost after this silence")
      ->default_val(3.0)->check(CLI::Range(1.0, 60.0));
  cmd->add_flag("--no-stream-requests", o->no_streams, "do not send SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM");
  auto* k = cmd->add_option("--signing-key", o->key_hex, "MAVLink 2 signing key, 64 hex digits");
  cmd->add_option("--signing-passphrase", o->passphrase, "MAVLink 2 signing passphrase (key = SHA-256, as Mission Planner)")
      ->excludes(k);
  cmd->add_option("--signing-link-id", o->link_id, "link id in our signatures")->default_val(0)->check(CLI::Range(0, 255));
  cmd->add_flag("--accept-unsigned", o->cfg.fc.accept_unsigned, "with signing: still accept unsigned incoming frames");
  cmd->add_option("--tlog", o->cfg.fc.tlog_path, "record the link (both directions) to this .tlog");
  cmd->add_option("--status-every-s", o->cfg.status_every_s, "print a JSON status line this often (0: only at exit)")
      ->default_val(5.0)->check(CLI::Range(0.0, 3600.0));
  cmd->add_option("--duration-s", o->cfg.duration_s, "stop after this long (0: run until stopped)")
      ->default_val(0.0)->check(CLI::Range(0.0, 1e7));
  cmd->add_option("--realtime-priority", o->rt, "SCHED_FIFO priority for the GPS_INPUT timer (0: normal scheduling)")
      ->default_val(10)->check(CLI::Range(0, 99));
  cmd->add_option("--config", o->config_file,
                  "YAML file with any of these options as 'name: value' (e.g. /etc/orthonav/orthonav.yaml; "
                  "the command line wins); mistakes are reported as FILE:LINE:COLUMN");
  return o;
}

}  // namespace

void add_run(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("run", "run the live link to the autopilot: heartbeat, sensor ingest, GPS_INPUT, "
                                        "telemetry and commands (Ctrl-C / SIGTERM stop it)");
  auto o = add_run_options(cmd);
  cmd->callback([&action, cmd, o] {
    action = [=] {
      const service::ServiceConfig c = o->build(*cmd);
      install_signal_handlers();
      use_nonblocking_stderr_logging();
      o->log_applied();
      const int rc = service::run_service(c, g_stop);
      spdlog::shutdown();
      return rc;
    };
  });
}

void add_doctor(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("doctor", "pre-flight checklist for the set-up `run` would fly with (same options, same "
                                           "--config): autopilot parameters, sensor streams, camera, map and DEM coverage "
                                           "of the corridor, clock, disk, state file, API port, temperatures; exit 1 on any FAIL");
  auto o = add_run_options(cmd);
  auto json = std::make_shared<bool>(false);
  auto d = std::make_shared<service::DoctorOptions>();
  cmd->add_flag("--json", *json, "print the checklist as JSON")->group("Doctor");
  cmd->add_option("--measure-s", d->measure_s, "how long sensor streams and the camera are measured")
      ->default_val(3.0)->check(CLI::Range(0.5, 60.0))->group("Doctor");
  cmd->add_option("--link-timeout-s", d->link_timeout_s, "how long to wait for the autopilot's heartbeat")
      ->default_val(10.0)->check(CLI::Range(1.0, 120.0))->group("Doctor");
  cmd->callback([&action, cmd, o, json, d] {
    action = [=] {
      const service::ServiceConfig c = o->build(*cmd);
      service::DoctorOptions dopt = *d;
      dopt.config_file = o->config_file;
      if (!*json) std::cout << "orthonav doctor: pre-flight checklist for " << c.fc_connection << "\n" << std::flush;
      // The checklist is stdout; the link's and the map's log lines go to stderr, warnings only.
      auto logger = spdlog::stderr_color_mt("doctor");
      logger->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
      spdlog::set_default_logger(logger);
      spdlog::set_level(spdlog::level::warn);
      const auto report = service::run_doctor(c, dopt);
      if (*json) std::cout << report.to_json().dump(2) << std::endl;
      else std::cout << report.to_text() << std::flush;
      return report.ready() ? 0 : 1;
    };
  });
}

void add_mavlink(CLI::App& app, Action& action) {
  auto* group = app.add_subcommand("mavlink", "MAVLink tools for integrators");
  group->require_subcommand(1);
  auto* cmd = group->add_subcommand(
      "dump", "decode a raw byte capture, a .tlog, or a live connection to JSON lines (one message per line)");
  auto o = std::make_shared<DumpOptions>();
  cmd->add_option("input", o->input, "file (raw bytes or .tlog) or connection (udp://, udpout://, tcp://, serial:)")
      ->required();
  cmd->add_option("--format", o->format, "file format")->default_val("auto")->check(CLI::IsMember({"auto", "raw", "tlog"}));
  cmd->add_option("--count", o->count, "stop after this many messages (0: all)")->default_val(0);
  cmd->add_option("--duration-s", o->duration_s, "live input: stop after this long (0: until Ctrl-C)")->default_val(0.0);
  auto* k = cmd->add_option("--signing-key", o->key_hex, "verify signed frames with this key (64 hex digits)");
  cmd->add_option("--signing-passphrase", o->passphrase, "verify signed frames with the key of this passphrase")->excludes(k);
  cmd->callback([&action, o] {
    action = [o] {
      std::optional<mavlink::SignatureVerifier> verifier;
      if (auto key = signing_key(o->key_hex, o->passphrase)) verifier.emplace(*key);
      mavlink::SignatureVerifier* v = verifier ? &*verifier : nullptr;
      if (link::looks_like_connection(o->input)) return dump_live(*o, v);
      if (!fs::exists(o->input))
        throw std::runtime_error("'" + o->input + "' is neither a file nor a connection (udp://, udpout://, tcp://, serial:)");
      return dump_file(*o, v);
    };
  });
}

}  // namespace orthonav::app
