// `orthonav autopilot-sim` (a simulated ArduPlane for closed-loop tests) and `orthonav camera
// check` (open a camera source and measure what it delivers).
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <iostream>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "autopilot_sim/autopilot_sim.hpp"
#include "camera/frame_source.hpp"
#include "camera/camera_check.hpp"
#include "commands.hpp"
#include "fc/clock.hpp"

namespace fs = std::filesystem;

namespace orthonav::app {

namespace {

std::atomic<bool> g_sim_stop{false};
extern "C" void on_sim_signal(int) { g_sim_stop.store(true); }

autopilot_sim::HintPlan parse_hint(const std::string& text) {
  autopilot_sim::HintPlan h;
  try {
    const auto colon = text.find(':');
    std::size_t used = 0;
    h.t_s = std::stod(text.substr(0, colon), &used);
    if (colon != std::string::npos) h.offset_m = std::stod(text.substr(colon + 1));
    if (!(h.t_s >= 0) || !std::isfinite(h.offset_m) || std::fabs(h.offset_m) > 5000) throw std::invalid_argument("range");
  } catch (const std::exception&) {
    throw CLI::ValidationError("--hint-at", "'" + text + "' is not T[:OFFSET_M] (seconds, metres off the truth)");
  }
  return h;
}

std::string listen_spec(const std::string& text) {
  // --listen tcp://ADDR:PORT means: serve that port (as SITL does).
  if (text.starts_with("tcp://")) return "tcpin://" + text.substr(6);
  return text;
}

}  // namespace

void add_autopilot_sim(CLI::App& app, Action& action) {
  auto* cmd = app.add_subcommand("autopilot-sim",
                                 "a simulated ArduPlane in real time for closed-loop tests of `orthonav run`: serves "
                                 "MAVLink, flies the simulator's fixed wing, scores the GPS_INPUT it receives");
  auto cfg = std::make_shared<autopilot_sim::AutopilotSimConfig>();
  auto blanks = std::make_shared<std::vector<std::string>>();
  auto outages = std::make_shared<std::vector<std::string>>();
  auto hints = std::make_shared<std::vector<std::string>>();
  auto listen = std::make_shared<std::string>("tcp://127.0.0.1:5760");
  auto out = std::make_shared<std::string>();
  auto params = std::make_shared<std::vector<std::string>>();
  cmd->add_option("--map", cfg->map_path, "imagery orthonav matches against (the route stays over it)")->required();
  cmd->add_option("--render-from", cfg->render_from_path, "imagery the camera sees (the route stays over it too)");
  cmd->add_option("--seed", cfg->seed, "route, wind and sensor errors")->default_val(1);
  cmd->add_option("--route", cfg->route_file, "waypoint CSV lat_deg,lon_deg[,alt_agl_m]; default an automatic route");
  cmd->add_option("--duration-s", cfg->duration_s, "flight time after the client connects")->default_val(180.0);
  cmd->add_option("--altitude-m", cfg->altitude_agl_m, "height above the flat ground")->default_val(400.0);
  cmd->add_option("--speed-mps", cfg->speed_mps, "airspeed (15-35)")->default_val(25.0);
  cmd->add_option("--wind-mps", cfg->wind_speed_mps, "mean wind")->default_val(5.0);
  cmd->add_option("--wind-from-deg", cfg->wind_from_deg, "wind direction (from)")->default_val(250.0);
  cmd->add_option("--ground-elevation-m", cfg->ground_elevation_m, "flat ground height (MSL)")->default_val(0.0);
  cmd->add_option("--blank", *blanks, "camera sees cloud START:END seconds (repeatable; NAMED_VALUE_FLOAT sim_cloud)");
  cmd->add_option("--outage", *outages, "the autopilot sends nothing START:END seconds (repeatable)");
  cmd->add_option("--gps-jam-at", cfg->gps_jam_at_s, "its own GPS has a 3D fix until then (0: never)")->default_val(5.0);
  cmd->add_option("--ahrs-slow-tilt-deg", cfg->ahrs_slow_tilt_deg,
                  "ATTITUDE's slow roll/pitch error, sigma per axis (Gauss-Markov, tau 30 s; an AHRS without GPS)")
      ->default_val(0.0)
      ->check(CLI::Range(0.0, 3.0));
  cmd->add_option("--hint-at", *hints, "send an operator hint T[:OFFSET_M] (MAV_CMD_USER_1, repeatable)");
  cmd->add_flag("--navigate-on-gps-input", cfg->navigate_on_gps_input,
                "guidance flies the route on the position GPS_INPUT gives, as a real autopilot would");
  cmd->add_option("--score-after-s", cfg->score_after_s, "do not score GPS_INPUT received before this")->default_val(0.0);
  cmd->add_option("--wait-for-client-s", cfg->wait_for_client_s, "give up when nobody connects")->default_val(60.0);
  cmd->add_option("--listen", *listen, "serve this (tcp://ADDR:PORT, as SITL does; udp:// and serial: work too)");
  cmd->add_option("--out", *out, "folder for score.json, gps_input.csv, truth.csv, statustext.csv")->required();
  cmd->add_option("--param", *params,
                  "NAME=VALUE: answer PARAM_REQUEST_READ with this value (NAME=none: no such parameter); repeatable");
  cmd->callback([&action, cfg, blanks, outages, hints, listen, out, params] {
    action = [=] {
      autopilot_sim::AutopilotSimConfig c = *cfg;
      for (const auto& b : *blanks) c.blank_spans_s.push_back(parse_span(b, "--blank"));
      for (const auto& o : *outages) c.outages_s.push_back(parse_span(o, "--outage"));
      for (const auto& h : *hints) c.hints.push_back(parse_hint(h));
      for (const auto& p : *params) {
        const auto eq = p.find('=');
        const std::string name = p.substr(0, eq), value = eq == std::string::npos ? "" : p.substr(eq + 1);
        if (name.empty() || name.size() > 16 || value.empty())
          throw std::invalid_argument("--param '" + p + "' is not NAME=VALUE (a name of up to 16 characters)");
        if (value == "none") {
          c.param_overrides[name] = std::nullopt;
          continue;
        }
        std::size_t used = 0;
        float v = 0;
        try {
          v = std::stof(value, &used);
        } catch (const std::exception&) {
        }
        if (used != value.size()) throw std::invalid_argument("--param '" + p + "': the value must be a number or none");
        c.param_overrides[name] = v;
      }
      std::sort(c.hints.begin(), c.hints.end(), [](const auto& a, const auto& b) { return a.t_s < b.t_s; });
      c.listen = listen_spec(*listen);
      c.out_dir = *out;
      std::signal(SIGINT, on_sim_signal);
      std::signal(SIGTERM, on_sim_signal);
      std::signal(SIGPIPE, SIG_IGN);
      const nlohmann::json score = autopilot_sim::run_autopilot_sim(c, g_sim_stop);
      std::cout << score.dump() << std::endl;
      return 0;
    };
  });
}

void add_camera(CLI::App& app, Action& action) {
  auto* group = app.add_subcommand("camera", "camera tools for integrators");
  group->require_subcommand(1);
  auto* cmd = group->add_subcommand("check", "open a camera source and print its measured rate, exposure spacing, "
                                             "frame size and keypoint density; save a few frames");
  auto src = std::make_shared<std::string>();
  auto config = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>("camera-check");
  auto seconds = std::make_shared<double>(5.0);
  auto save = std::make_shared<int>(3);
  cmd->add_option("source", *src, "v4l2:/dev/videoN[:WxH[@FPS]], gst:PIPELINE, dataset:DIR")->required();
  cmd->add_option("--camera-config", *config, "camera YAML (checks that the frame size matches it)");
  cmd->add_option("--seconds", *seconds, "how long to measure")->default_val(5.0)->check(CLI::Range(0.5, 600.0));
  cmd->add_option("--save", *save, "frames to save")->default_val(3)->check(CLI::Range(0, 100));
  cmd->add_option("--out", *out, "folder for the saved frames")->default_val("camera-check");
  cmd->callback([&action, src, config, out, seconds, save] {
    action = [=] {
      camera::SourceOptions so;
      if (!config->empty()) so.config = camera::load_camera_config(*config);
      so.clock = [] { return fc::to_t_s(std::chrono::steady_clock::now()); };
      if (src->starts_with("render:"))
        throw std::runtime_error("render: frames need a simulator's pose: check them through `orthonav run --camera render:...`");
      auto source = camera::make_frame_source(*src, so);
      const auto check = camera::measure_camera(*source, so.clock, *seconds, *save);
      if (!check.error.empty() && check.frames == 0) throw std::runtime_error(check.error);
      if (!check.error.empty()) std::cerr << "camera check: " << check.error << "\n";
      fs::create_directories(*out);
      int saved = 0;
      for (const auto& img : check.kept)
        cv::imwrite((fs::path(*out) / ("frame_" + std::to_string(saved++) + ".jpg")).string(), img);
      nlohmann::json j = camera::to_json(check);
      if (check.frames > 0 && !config->empty())
        j["matches_camera_config"] = check.size.width == so.config.model.width_px && check.size.height == so.config.model.height_px;
      j["saved"] = saved;
      j["saved_to"] = *out;
      std::cout << j.dump(2) << std::endl;
      return check.frames == 0 ? 1 : 0;
    };
  });
}

}  // namespace orthonav::app
