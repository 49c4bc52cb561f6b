// A camera for a simulated autopilot without Gazebo or a GPU: each frame is the product's own
// renderer looking down from the true pose the simulator reports (SIM_STATE / SIMSTATE), through
// the simulated sensor chain, stamped now: the pose is carried to the exposure (now, or now plus the
// time_offset the test gives it) with its velocity and body rate. No fresh pose, no frame (the
// camera "stops").
#include <atomic>
#include <chrono>
#include <filesystem>
#include <ctime>
#include <cmath>
#include <numbers>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <spdlog/spdlog.h>

#include "camera/sources.hpp"
#include "geo/attitude.hpp"
#include "maps/geo_raster.hpp"
#include "sim/geometric_change.hpp"
#include "sim/terrain.hpp"
#include "sim/camera.hpp"
#include "sim/random.hpp"
#include "sim/renderer.hpp"
#include "sim/sensor.hpp"

namespace orthonav::camera {

namespace {

constexpr double kMaxPoseAgeS = 0.5;

// How the rendered world differs from the map (docs/vision.md, the simulated world).
struct WorldOptions {
  double season = 0.0;            // seasonal/photometric change 0..1.5
  double geometric_change = 0.0;  // content change 0..3
  double misregistration_m = 0.0; // the map's smooth misregistration against the world, RMS per axis
  double map_offset_m = 0.0;      // and its global offset
  // The camera mounted off the IMU by this (roll, pitch, yaw about the body axes): it renders from
  // the body turned by it, while the navigator believes the nominal mount.
  geo::EulerRad mount_error{};
  // Each frame is exposed this long after its timestamp (the simulator's camera time offset, the
  // filter's t_cam): a delay in the camera chain the configuration does not know.
  double time_offset_s = 0.0;
};

class RenderSource final : public FrameSource {
 public:
  // The imagery is loaded (and seasonally changed) by the first open(), on the capture thread:
  // seconds for a large raster, which must not hold up the service's start (a real camera, too,
  // comes up after the service). A missing file still fails here. Throws std::runtime_error.
  RenderSource(std::string path, WorldOptions world, std::uint64_t seed, const SourceOptions& o)
      : path_(std::move(path)), world_(world), seed_(seed), o_(o) {
    if (!std::filesystem::exists(path_)) throw std::runtime_error("camera render: imagery '" + path_ + "' does not exist");
  }
  std::string describe() const override { return "render " + path_; }
  double cpu_s() const override { return cpu_s_.load(); }

  std::string open() override {
    if (!raster_) {
      try {
        maps::GeoRaster r = sim::changed_world(maps::GeoRaster::open(path_), world_.geometric_change, world_.season, seed_);
        raster_.emplace(std::move(r));
      } catch (const std::exception& e) {
        return "camera render: imagery: " + std::string(e.what());
      }
    }
    const auto& cam = o_.config.model;
    sensor_.emplace(sim::SensorParams{}, cv::Size(cam.width_px, cam.height_px), 6.0 * 3600.0,
                    sim::derive_seed(seed_, "sensor"));
    next_t_ = o_.clock();
    return {};
  }
  void close() override {}

  ReadResult read(CapturedFrame& out, int timeout_ms) override {
    const double now0 = o_.clock();
    if (next_t_ > now0) {
      const double wait = std::min(next_t_ - now0, timeout_ms * 1e-3);
      std::this_thread::sleep_for(std::chrono::duration<double>(wait));
      if (o_.clock() < next_t_) return {ReadStatus::kTimeout, {}};
    }
    const double now = o_.clock();
    next_t_ = std::max(next_t_ + 1.0 / o_.config.rate_hz, now);
    const std::optional<SimPose> pose = o_.pose ? o_.pose() : std::nullopt;
    if (!pose || !pose->has_alt || now - pose->t_s > kMaxPoseAgeS) return {ReadStatus::kTimeout, {}};
    if (!frame_) frame_.emplace(geo::LatLonAlt{pose->lat_deg, pose->lon_deg, o_.ground_elevation_m});
    // The pose arrived a little before the exposure: carry it there with its velocity and body
    // rate (a pose 30 ms old in a 20 deg/s turn is 0.6 deg off, 4 m on the ground from 400 m).
    const double dt = now + world_.time_offset_s - pose->t_s;
    Eigen::Vector3d p = frame_->to_ned({pose->lat_deg, pose->lon_deg, pose->alt_msl_m});
    if (pose->has_velocity) p += dt * Eigen::Vector3d(pose->v_ned_mps[0], pose->v_ned_mps[1], pose->v_ned_mps[2]);
    Eigen::Quaterniond q_body = geo::quat_from_euler({pose->roll_rad, pose->pitch_rad, pose->yaw_rad});
    if (pose->has_body_rate)
      q_body = q_body * geo::quat_exp(dt * Eigen::Vector3d(pose->body_rate_radps[0], pose->body_rate_radps[1],
                                                            pose->body_rate_radps[2]));
    const Eigen::Quaterniond q = q_body * geo::quat_from_euler(world_.mount_error);
    const auto& cam = o_.config.model;
    if (!renderer_) {
      renderer_.emplace(*raster_, *frame_, cam, sim::Terrain::flat(0.0),
                        sim::Misregistration::draw(world_.misregistration_m, 600.0, world_.map_offset_m, seed_), 16);
    }
    timespec c0{};
    ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
    cv::Mat radiance;
    if (pose->in_cloud) {
      radiance = sensor_->cloud_radiance(static_cast<int>(seq_));
    } else {
      radiance = renderer_->render(sim::camera_pose(cam, p, q)).radiance_bgr;
    }
    out.image = sensor_->expose(radiance, now - t_first(now), Eigen::Vector2d::Zero(), static_cast<int>(seq_));
    timespec c1{};
    ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
    cpu_s_.store(cpu_s_.load() + static_cast<double>(c1.tv_sec - c0.tv_sec) + 1e-9 * static_cast<double>(c1.tv_nsec - c0.tv_nsec));
    out.t_s = now;
    out.seq = ++seq_;
    return {};
  }

 private:
  double t_first(double now) {
    if (!t_first_) t_first_ = now;
    return *t_first_;
  }
  std::string path_;
  WorldOptions world_;
  std::uint64_t seed_;
  SourceOptions o_;
  std::optional<maps::GeoRaster> raster_;
  std::optional<geo::LocalFrame> frame_;
  std::optional<sim::Renderer> renderer_;
  std::optional<sim::SensorModel> sensor_;
  std::optional<double> t_first_;
  double next_t_ = 0.0;
  std::uint64_t seq_ = 0;
  std::atomic<double> cpu_s_{0.0};
};

}  // namespace

std::unique_ptr<FrameSource> make_render_source(const std::string& arg, const SourceOptions& o) {
  std::stringstream ss(arg);
  std::string path, part;
  std::getline(ss, path, ',');
  WorldOptions world;
  std::uint64_t seed = 1;
  const std::string usage =
      "expected render:IMAGERY[,season=S][,change=C][,misreg=M][,offset=O][,mount=R/P/Y][,time_offset=MS][,seed=N]";
  double mount_deg[3] = {0.0, 0.0, 0.0};
  while (std::getline(ss, part, ',')) {
    try {
      if (part.starts_with("season=")) world.season = std::stod(part.substr(7));
      else if (part.starts_with("change=")) world.geometric_change = std::stod(part.substr(7));
      else if (part.starts_with("misreg=")) world.misregistration_m = std::stod(part.substr(7));
      else if (part.starts_with("offset=")) world.map_offset_m = std::stod(part.substr(7));
      else if (part.starts_with("seed=")) seed = std::stoull(part.substr(5));
      else if (part.starts_with("time_offset=")) {
        std::size_t used = 0;
        const std::string v = part.substr(12);
        world.time_offset_s = std::stod(v, &used) * 1e-3;
        if (used != v.size()) throw std::invalid_argument(part);
      }
      else if (part.starts_with("mount=")) {
        std::stringstream m(part.substr(6));
        std::string v;
        for (int i = 0; i < 3; ++i) {
          if (!std::getline(m, v, '/')) throw std::invalid_argument(part);
          std::size_t used = 0;
          mount_deg[i] = std::stod(v, &used);
          if (used != v.size()) throw std::invalid_argument(part);
        }
        if (std::getline(m, v, '/')) throw std::invalid_argument(part);
      }
      else throw std::invalid_argument(part);
    } catch (const std::exception&) {
      throw std::invalid_argument("camera 'render:" + arg + "': " + usage + ", not '" + part + "'");
    }
  }
  if (path.empty()) throw std::invalid_argument("camera 'render:': give the imagery to render from (render:IMAGERY)");
  if (!(world.season >= 0.0 && world.season <= 1.5)) throw std::invalid_argument("camera render: season must be 0..1.5");
  if (!(world.geometric_change >= 0.0 && world.geometric_change <= 3.0))
    throw std::invalid_argument("camera render: change must be 0..3");
  if (!(world.misregistration_m >= 0.0 && world.misregistration_m <= 50.0) ||
      !(world.map_offset_m >= 0.0 && world.map_offset_m <= 200.0))
    throw std::invalid_argument("camera render: misreg must be 0..50 m and offset 0..200 m");
  if (!(std::abs(world.time_offset_s) <= 0.2)) throw std::invalid_argument("camera render: time_offset must be within +-200 ms");
  for (double d : mount_deg)
    if (!(std::abs(d) <= 5.0)) throw std::invalid_argument("camera render: mount must be R/P/Y within +-5 deg each");
  world.mount_error = {mount_deg[0] * std::numbers::pi / 180.0, mount_deg[1] * std::numbers::pi / 180.0,
                       mount_deg[2] * std::numbers::pi / 180.0};
  return std::make_unique<RenderSource>(path, world, seed, o);
}

}  // namespace orthonav::camera
