// `orthonav run`: the live service wiring. The flight-controller link feeds the estimator (the
// dead-reckoning baseline until the filter lands) on the link's reader thread; every estimate is
// published lock-free for the GPS_INPUT timer; telemetry and hints flow back. Altitudes are MSL
// throughout (the estimator is initialised with an MSL altitude and fed MSL altitudes).
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "estimation/dead_reckoning.hpp"
#include "fc/fc_link.hpp"
#include "fc/latest_value.hpp"
#include "service/nav_policy.hpp"

namespace orthonav::service {

struct InitPosition {
  double lat_deg = 0.0, lon_deg = 0.0, alt_msl_m = 0.0;
};

struct ServiceConfig {
  std::string fc_connection;           // see link/connection.hpp
  fc::FcConfig fc;
  std::optional<InitPosition> init;    // --init; otherwise the autopilot's GLOBAL_POSITION_INT / GPS_RAW_INT
  double init_sigma_m = 10.0;          // 1-sigma of an --init or GLOBAL_POSITION_INT start position
  double hint_sigma_m = 200.0;         // an operator hint (E5 MANUAL)
  double status_every_s = 5.0;         // status JSON line on stdout; 0: only at exit
  double duration_s = 0.0;             // 0: until stopped
  NavPolicyConfig policy;
};

class Service {
 public:
  // Throws std::invalid_argument for a bad connection string or configuration.
  explicit Service(ServiceConfig cfg);
  ~Service();
  void start();
  void stop();
  nlohmann::json status() const;

 private:
  // Reader thread.
  void on_imu(const fc::ImuSample& s);
  void on_attitude(const fc::AttitudeSample& s);
  void on_altitude(const fc::AltitudeSample& s);
  void on_fix(const fc::AutopilotFix& f);
  void on_hint(const fc::ReLocalizationHint& h);
  void initialize(double t_s, const InitPosition& p, double sigma_m, const std::array<double, 3>& v_ned, Source src,
                  const std::string& what);
  void publish(double t_s);

  ServiceConfig cfg_;
  std::unique_ptr<fc::FcLink> fc_;

  // Owned by the reader thread.
  estimation::DeadReckoningEstimator estimator_;
  bool initialized_ = false;
  Source source_override_ = Source::kUnknown;  // kHint after an operator hint
  std::optional<double> last_alt_msl_m_;
  std::optional<fc::AutopilotFix> pending_gps_raw_;
  std::optional<fc::ReLocalizationHint> pending_hint_;
  double sigma_ref_t_s_ = 0.0, sigma_ref_m_ = 0.0;
  double last_speed_sigma_ = 0.0;

  // Estimate hand-over to the GPS_INPUT timer (single producer: reader; single consumer: timer).
  fc::LatestValue<NavSnapshot> latest_;
  // Telemetry values, written by the reader thread, read by housekeeping.
  std::atomic<float> gps_conf_{0.0f}, gps_drift_m_{0.0f};
  std::atomic<uint64_t> estimates_published_{0};
  std::atomic<bool> initialized_flag_{false};
  mutable std::mutex status_mutex_;
  std::string init_source_;
};

// Runs until `stop` becomes true (signal handler) or duration_s passes; prints status lines.
int run_service(const ServiceConfig& cfg, const std::atomic<bool>& stop);

}  // namespace orthonav::service
