// `orthonav doctor`: the pre-flight checklist for the configuration `orthonav run` would fly with.
// It reads the autopilot's parameters (PARAM_REQUEST_READ), measures its sensor streams and the
// camera, and checks map and DEM coverage of the corridor, the clock, disk space, the state file,
// the API port and the temperatures. Every item that is not right says how to fix it.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "service/service.hpp"

namespace orthonav::service {

enum class Verdict { kPass, kWarn, kFail, kSkip };
const char* to_string(Verdict v);

struct DoctorItem {
  DoctorItem() = default;
  DoctorItem(std::string n, Verdict v = Verdict::kPass, std::string d = "", std::string f = "")
      : name(std::move(n)), verdict(v), detail(std::move(d)), fix(std::move(f)) {}
  std::string name;    // "GPS1_TYPE", "camera", ...
  Verdict verdict = Verdict::kPass;
  std::string detail;  // what was found
  std::string fix;     // what to change (not for a pass)
};

struct DoctorOptions {
  double link_timeout_s = 10.0;    // wait this long for the autopilot's heartbeat
  double measure_s = 3.0;          // sensor streams and the camera are measured this long
  double param_timeout_s = 1.0;    // one round of parameter requests waits this long for answers
  int param_rounds = 3;            // unanswered requests are sent again this many times in all
  double min_free_disk_mb = 1024;  // below: a warning; below a tenth of it: a failure
  std::string config_file;         // shown in the report when the options came from one
};

struct DoctorReport {
  std::vector<DoctorItem> items;
  int count(Verdict v) const;
  bool ready() const { return count(Verdict::kFail) == 0; }
  nlohmann::json to_json() const;
  std::string to_text() const;  // the checklist as an operator reads it
};

// Runs every check (blocks for a few seconds: link, streams, camera). Never throws for what it
// checks: a fault is a failed item. The autopilot is sent no GPS_INPUT.
DoctorReport run_doctor(const ServiceConfig& cfg, const DoctorOptions& options = {});

// --- the autopilot's parameters (pure) ---
struct ParamContext {
  int gps_id = 0;                  // GPS_INPUT's gps_id: the zero-based instance that must be type 14
  std::optional<int> serial_baud;  // the companion's UART baud rate; nullopt: a network link
};
// The names to request (ArduPilot 4.6+ names and their older forms).
std::vector<std::string> wanted_autopilot_params(const ParamContext& ctx);
// The items for what was read; a name missing from `params` was not answered.
std::vector<DoctorItem> check_autopilot_params(const std::map<std::string, float>& params, const ParamContext& ctx);

}  // namespace orthonav::service
