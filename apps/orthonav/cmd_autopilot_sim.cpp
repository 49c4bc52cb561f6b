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
  cmd->add_option("--hint-at", *hints, "send an operator hint T[:OFFSET_M] (MAV_CMD_USER_1, repeatable)");
  cmd->add_flag("--navigate-on-gps-input", cfg->navigate_on_gps_input,
                "guidance flies the route on the position GPS_INPUT gives, as a real autopilot would");
  cmd->add_option("--score-after-s", cfg->score_after_s, "do not score GPS_INPUT received before this")->default_val(0.0);
  cmd->add_option("--wait-for-client-s", cfg->wait_for_client_s, "give up when nobody connects")->default_val(60.0);
  cmd->add_option("--listen", *listen, "serve this (tcp://ADDR:PORT, as SITL does; udp:// and serial: work too)");
  cmd->add_option("--out", *out, "folder for score.json, gps_input.csv, truth.csv, statustext.csv")->required();
  cmd->callback([&action, cfg, blanks, outages, hints, listen, out] {
    action = [=] {
      autopilot_sim::AutopilotSimConfig c = *cfg;
      for (const auto& b : *blanks) c.blank_spans_s.push_back(parse_span(b, "--blank"));
      for (const auto& o : *outages) c.outages_s.push_back(parse_span(o, "--outage"));
      for (const auto& h : *hints) c.hints.push_back(parse_hint(h));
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
      if (const auto err = source->open(); !err.empty()) throw std::runtime_error(err);
      fs::create_directories(*out);
      std::vector<double> stamps, keypoints;
      cv::Size size;
      int saved = 0, channels = 0;
      bool ended = false;
      const double t0 = so.clock();
      while (so.clock() - t0 < *seconds) {
        camera::CapturedFrame f;
        const auto r = source->read(f, 200);
        if (r.status == camera::ReadStatus::kTimeout) continue;
        if (r.status != camera::ReadStatus::kFrame) {
          ended = r.status == camera::ReadStatus::kEnd;
          if (!ended) std::cerr << "camera check: " << r.error << "\n";
          break;
        }
        stamps.push_back(f.t_s);
        size = f.image.size();
        channels = f.image.channels();
        cv::Mat grey;
        if (f.image.channels() == 3) cv::cvtColor(f.image, grey, cv::COLOR_BGR2GRAY);
        else grey = f.image;
        std::vector<cv::Point2f> corners;
        cv::goodFeaturesToTrack(grey, corners, 2000, 0.01, 10.0);
        keypoints.push_back(1e6 * static_cast<double>(corners.size()) / static_cast<double>(grey.total()));
        if (saved < *save) cv::imwrite((fs::path(*out) / ("frame_" + std::to_string(saved++) + ".jpg")).string(), f.image);
      }
      source->close();
      nlohmann::json j;
      j["source"] = source->describe();
      j["frames"] = stamps.size();
      j["end_of_stream"] = ended;
      if (stamps.size() >= 2) {
        std::vector<double> d;
        for (std::size_t i = 1; i < stamps.size(); ++i) d.push_back(stamps[i] - stamps[i - 1]);
        double mean = 0, var = 0;
        for (double x : d) mean += x / static_cast<double>(d.size());
        for (double x : d) var += (x - mean) * (x - mean) / static_cast<double>(d.size());
        j["rate_hz"] = 1.0 / mean;
        j["exposure_spacing_ms"] = {{"mean", 1e3 * mean}, {"std", 1e3 * std::sqrt(var)},
                                    {"min", 1e3 * *std::min_element(d.begin(), d.end())},
                                    {"max", 1e3 * *std::max_element(d.begin(), d.end())}};
        j["time_ordered"] = std::all_of(d.begin(), d.end(), [](double x) { return x > 0; });
      }
      if (!stamps.empty()) {
        j["frame_size"] = {size.width, size.height};
        j["channels"] = channels;
        double mean = 0;
        for (double k : keypoints) mean += k / static_cast<double>(keypoints.size());
        j["keypoints_per_megapixel"] = mean;
        if (!config->empty())
          j["matches_camera_config"] = size.width == so.config.model.width_px && size.height == so.config.model.height_px;
      }
      j["saved"] = saved;
      j["saved_to"] = *out;
      std::cout << j.dump(2) << std::endl;
      return stamps.empty() ? 1 : 0;
    };
  });
}

}  // namespace orthonav::app
