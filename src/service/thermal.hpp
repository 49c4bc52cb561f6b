// Thermal policy (S4): the companion computer's temperature sets how often keyframes are matched
// against the map (<70 C every frame interval, 70-75 every 5-10, 75-80 every 10-15, >80 none and
// LOW confidence). The policy is pure (readings and times passed in); the readers are the edge.
#pragma once

#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "vision/keyframe_policy.hpp"

namespace orthonav::service {

using vision::ThermalLevel;
const char* to_string(ThermalLevel l);

struct ZoneTemp {
  std::string name;  // sysfs zone type or tegrastats label, e.g. "cpu-thermal", "tj"
  double temp_c = 0.0;
};

// One look at the temperatures: every zone read, and the hottest one the policy takes.
struct ThermalReading {
  std::vector<ZoneTemp> zones;
  int rejected = 0;  // unreadable, implausible or ignored zones
  std::optional<ZoneTemp> hottest() const;
};

struct ThermalPolicyOptions {
  double warm_c = 70.0, hot_c = 75.0, critical_c = 80.0;  // S4 bands; a level is entered at its threshold
  double hysteresis_c = 2.0;        // warm and hot are left this far below their thresholds
  double resume_below_c = 75.0;     // critical is left below this (S4: "resume below 75 C")
  double stale_after_s = 5.0;       // no reading this long: the level holds, the status says stale
};

struct ThermalTransition {
  ThermalLevel from, to;
  double temp_c;
};

class ThermalPolicy {
 public:
  explicit ThermalPolicy(ThermalPolicyOptions o = {}) : o_(o) {}
  // A reading's hottest temperature at t_s (nullopt: nothing readable). Up at once, down with hysteresis.
  std::optional<ThermalTransition> update(double t_s, std::optional<double> temp_c);
  ThermalLevel level() const { return level_; }
  std::optional<double> last_temp_c() const { return last_c_; }
  bool stale(double t_s) const { return last_t_s_ < 0 || t_s - last_t_s_ > o_.stale_after_s; }
  // The level a temperature falls in, without hysteresis.
  ThermalLevel band(double temp_c) const;

 private:
  ThermalPolicyOptions o_;
  ThermalLevel level_ = ThermalLevel::kNormal;
  std::optional<double> last_c_;
  double last_t_s_ = -1.0;
};

// --- readers (the edge) ---

// Zones whose type contains one of these (case-insensitive) are not taken: a Jetson's PMIC-Die zone
// reads a fixed 100 C, and tegrastats reports a powered-off GPU as -256 C (caught as implausible).
inline const std::vector<std::string> kDefaultIgnoredZones = {"pmic"};

// Reads DIR/thermal_zone*/{type,temp} (millidegrees C), as Linux exposes them in /sys/class/thermal.
ThermalReading read_sysfs_thermal(const std::string& dir, const std::vector<std::string>& ignore = kDefaultIgnoredZones);
// Parses the NAME@TEMPC fields of one tegrastats line ("... CPU@45.5C soc2@44.7C GPU@-256C tj@46.2C ...").
ThermalReading parse_tegrastats_line(const std::string& line, const std::vector<std::string>& ignore = kDefaultIgnoredZones);

// A background reader, once a second: "sysfs:DIR" (default /sys/class/thermal), "tegrastats[:CMD]"
// (default "tegrastats --interval 1000", one line a second from its stdout), or "none".
class ThermalMonitor {
 public:
  using Callback = std::function<void(const ThermalReading&)>;
  // Throws std::invalid_argument for an unknown source.
  ThermalMonitor(const std::string& source, Callback cb, double period_s = 1.0);
  ~ThermalMonitor();
  void start();
  void stop();
  const std::string& source() const { return source_; }

 private:
  void run_sysfs();
  void run_tegrastats();
  std::string source_, kind_, arg_;
  Callback cb_;
  double period_s_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace orthonav::service
