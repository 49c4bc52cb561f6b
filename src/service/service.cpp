#include "service/service.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <thread>

#include "link/connection.hpp"
#include "mavlink/messages.hpp"

namespace orthonav::service {

using namespace mavlink::enums;

Service::Service(ServiceConfig cfg) : cfg_(std::move(cfg)) {
  auto transport = link::make_transport(link::parse_connection(cfg_.fc_connection));
  fc::FcCallbacks cb;
  cb.ingest.on_imu = [this](const fc::ImuSample& s) { on_imu(s); };
  cb.ingest.on_attitude = [this](const fc::AttitudeSample& s) { on_attitude(s); };
  cb.ingest.on_altitude = [this](const fc::AltitudeSample& s) { on_altitude(s); };
  cb.ingest.on_fix = [this](const fc::AutopilotFix& f) { on_fix(f); };
  cb.on_hint = [this](const fc::ReLocalizationHint& h) { on_hint(h); };
  // The provider runs on the GPS_INPUT timer thread: a lock-free read and a few multiplications.
  auto provider = [this](const fc::TimeSample& now) -> std::optional<fc::GpsOutput> {
    const auto snap = latest_.read();
    if (!snap) return std::nullopt;
    return gps_output_at(*snap, fc::to_t_s(now.mono), cfg_.policy);
  };
  auto telemetry = [this] {
    fc::TelemetryValues v;
    v.gps_conf = gps_conf_.load();
    v.gps_drift_m = gps_drift_m_.load();
    v.sat_match = 0.0f;  // no satellite matcher in the baseline: inactive
    return v;
  };
  fc_ = std::make_unique<fc::FcLink>(cfg_.fc, std::move(transport), std::move(cb), provider, telemetry);
}

Service::~Service() { stop(); }

void Service::start() {
  if (cfg_.init) {
    // Before the link starts, so the reader thread sees an initialised estimator from the first sample.
    initialize(fc::to_t_s(std::chrono::steady_clock::now()), *cfg_.init, cfg_.init_sigma_m, {0, 0, 0}, Source::kInit,
               "--init");
  }
  fc_->start();
}

void Service::stop() {
  if (fc_) fc_->stop();
}

void Service::initialize(double t_s, const InitPosition& p, double sigma_m, const std::array<double, 3>& v_ned,
                         Source src, const std::string& what) {
  estimation::InitialFix fix;
  fix.t_s = t_s;
  fix.position = {p.lat_deg, p.lon_deg, p.alt_msl_m};
  fix.sigma_h_m = sigma_m;
  fix.v_ned_mps = Eigen::Vector3d(v_ned[0], v_ned[1], v_ned[2]);
  estimator_.initialize(fix);
  initialized_ = true;
  initialized_flag_.store(true);
  source_override_ = src == Source::kHint ? Source::kHint : Source::kUnknown;
  sigma_ref_t_s_ = t_s;
  sigma_ref_m_ = sigma_m;
  last_speed_sigma_ = 0.0;
  {
    std::lock_guard lock(status_mutex_);
    init_source_ = what;
  }
  spdlog::info("service: estimator initialised from {} at {:.7f}, {:.7f}, {:.1f} m MSL (sigma {:.0f} m)", what,
               p.lat_deg, p.lon_deg, p.alt_msl_m, sigma_m);
  fc_->post_statustext(MAV_SEVERITY_INFO, "orthonav: position initialised from " + what);
  publish(t_s);
}

void Service::publish(double t_s) {
  const estimation::NavEstimate e = estimator_.estimate_at(t_s);
  NavSnapshot s;
  s.t_s = t_s;
  s.valid = e.valid;
  s.lat_deg = e.position.lat_deg;
  s.lon_deg = e.position.lon_deg;
  s.alt_msl_m = e.position.alt_m;
  s.vn_mps = e.v_ned_mps.x();
  s.ve_mps = e.v_ned_mps.y();
  s.vd_mps = e.v_ned_mps.z();
  s.horiz_sigma_m = e.horiz_sigma_m;
  s.source = source_override_ != Source::kUnknown ? source_override_ : parse_source(e.source);
  // Velocity uncertainty is not part of NavEstimate: use how fast the position sigma grows.
  if (t_s - sigma_ref_t_s_ >= 0.5) {
    last_speed_sigma_ = std::max(0.0, (e.horiz_sigma_m - sigma_ref_m_) / (t_s - sigma_ref_t_s_));
    sigma_ref_t_s_ = t_s;
    sigma_ref_m_ = e.horiz_sigma_m;
  }
  s.speed_sigma_mps = last_speed_sigma_;
  latest_.publish(s);
  estimates_published_.fetch_add(1, std::memory_order_relaxed);
  const Level l = level_for(s.source, s.horiz_sigma_m);
  gps_conf_.store(s.valid ? static_cast<float>(l.confidence) : 0.0f);
  gps_drift_m_.store(static_cast<float>(s.horiz_sigma_m));
}

void Service::on_imu(const fc::ImuSample& s) {
  if (!initialized_) return;
  estimation::ImuInput in;
  in.t_s = s.t_s;
  in.gyro_radps = Eigen::Vector3d(s.gyro_radps[0], s.gyro_radps[1], s.gyro_radps[2]);
  in.accel_mps2 = Eigen::Vector3d(s.accel_mps2[0], s.accel_mps2[1], s.accel_mps2[2]);
  estimator_.on_imu(in);
  publish(s.t_s);
}

void Service::on_attitude(const fc::AttitudeSample& s) {
  if (!initialized_) return;
  estimator_.on_attitude({s.t_s, s.roll_rad, s.pitch_rad, s.yaw_rad});
}

void Service::on_altitude(const fc::AltitudeSample& s) {
  last_alt_msl_m_ = s.alt_msl_m;
  if (pending_hint_) {
    const auto h = *pending_hint_;
    pending_hint_.reset();
    on_hint(h);
  }
  if (!initialized_) return;
  estimator_.on_altitude({s.t_s, s.alt_msl_m});
}

void Service::on_fix(const fc::AutopilotFix& f) {
  if (initialized_) return;  // start-up only: once we feed GPS_INPUT, the autopilot's position is partly ours
  if (f.msgid == mavlink::GpsRawInt::kId) {
    // Prefer GLOBAL_POSITION_INT (the autopilot's fused solution); use GPS_RAW_INT if that does not come.
    if (!pending_gps_raw_) pending_gps_raw_ = f;
    if (f.t_s - pending_gps_raw_->t_s < 2.0) return;
  }
  const double sigma = f.sigma_h_m > 0 ? std::max(f.sigma_h_m, 1.0)
                       : (pending_gps_raw_ && pending_gps_raw_->sigma_h_m > 0) ? std::max(pending_gps_raw_->sigma_h_m, 1.0)
                                                                               : cfg_.init_sigma_m;
  initialize(f.t_s, {f.lat_deg, f.lon_deg, f.alt_msl_m}, sigma, f.has_velocity ? f.v_ned_mps : std::array<double, 3>{},
             Source::kInit, f.msgid == mavlink::GpsRawInt::kId ? "autopilot GPS_RAW_INT" : "autopilot GLOBAL_POSITION_INT");
}

void Service::on_hint(const fc::ReLocalizationHint& h) {
  if (!last_alt_msl_m_) {
    spdlog::warn("service: hint kept until the autopilot reports an altitude");
    pending_hint_ = h;
    return;
  }
  if (initialized_) {
    const auto e = estimator_.estimate_at(h.t_s);
    // A hint is coarse (E5: 200 m). It replaces the estimate only if that is worse.
    if (e.valid && e.horiz_sigma_m <= cfg_.hint_sigma_m) {
      spdlog::info("service: hint not applied: current estimate (sigma {:.0f} m) is better than a {:.0f} m hint",
                   e.horiz_sigma_m, cfg_.hint_sigma_m);
      return;
    }
    initialize(h.t_s, {h.lat_deg, h.lon_deg, *last_alt_msl_m_}, cfg_.hint_sigma_m,
               {e.v_ned_mps.x(), e.v_ned_mps.y(), 0.0}, Source::kHint, "operator hint");
    return;
  }
  initialize(h.t_s, {h.lat_deg, h.lon_deg, *last_alt_msl_m_}, cfg_.hint_sigma_m, {0, 0, 0}, Source::kHint,
             "operator hint");
}

nlohmann::json Service::status() const {
  nlohmann::json j;
  j["estimator"] = {{"name", estimator_.name()}, {"initialised", initialized_flag_.load()},
                    {"estimates", estimates_published_.load()}, {"gps_conf", gps_conf_.load()},
                    {"drift_m", gps_drift_m_.load()}};
  {
    std::lock_guard lock(status_mutex_);
    j["estimator"]["init_source"] = init_source_;
  }
  j["fc"] = fc_->status();
  return j;
}

int run_service(const ServiceConfig& cfg, const std::atomic<bool>& stop) {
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
