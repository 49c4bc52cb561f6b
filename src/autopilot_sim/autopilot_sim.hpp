// A simulated ArduPlane for closed-loop tests: flies the simulator's fixed-wing model in real time
// and talks MAVLink 2 to `orthonav run` as ArduPlane does to a companion computer: HEARTBEAT,
// SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM answered (HIGHRES_IMU refused, as ArduPlane does),
// RAW_IMU, ATTITUDE, SCALED_PRESSURE, VFR_HUD, GLOBAL_POSITION_INT, GPS_RAW_INT, EKF_STATUS_REPORT,
// SYSTEM_TIME, SIMSTATE / SIM_STATE with the true pose, routed operator hints, COMMAND_ACKs,
// PARAM_VALUE for PARAM_REQUEST_READ (a parameter table that tests can misconfigure). It
// consumes GPS_INPUT and scores it against its truth at exit; optionally it navigates on it.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace orthonav::autopilot_sim {

struct HintPlan {
  double t_s = 0.0;         // sim time to send MAV_CMD_USER_1
  double offset_m = 100.0;  // the hint's error (north of the truth), as an operator's estimate has
};

struct AutopilotSimConfig {
  std::string map_path;          // imagery orthonav matches against (route coverage)
  std::string render_from_path;  // imagery the camera sees (route coverage too); empty = map_path
  uint64_t seed = 1;
  std::string route_file;        // empty = automatic route over valid imagery
  double duration_s = 180.0;     // from the first client connection
  double altitude_agl_m = 400.0;
  double speed_mps = 25.0;
  double wind_speed_mps = 5.0, wind_from_deg = 250.0;
  double ground_elevation_m = 0.0;
  std::vector<std::pair<double, double>> blank_spans_s;  // camera sees cloud (NAMED_VALUE_FLOAT sim_cloud)
  std::vector<std::pair<double, double>> outages_s;      // the autopilot sends nothing (IMU and camera vanish)
  double gps_jam_at_s = 5.0;     // its own GPS: 3D fix until then, no fix after (0: never a fix)
  // Its ATTITUDE's slow roll/pitch error (an AHRS without GPS), sigma per axis, Gauss-Markov tau 30 s (0: none).
  double ahrs_slow_tilt_deg = 0.0;
  std::vector<HintPlan> hints;
  bool navigate_on_gps_input = false;  // guidance flies on what GPS_INPUT says, not on the truth
  std::string listen = "tcpin://127.0.0.1:5760";
  double wait_for_client_s = 60.0;
  double score_after_s = 0.0;    // GPS_INPUT received before this (sim time) is not scored
  std::filesystem::path out_dir;
  double model_rate_hz = 200.0;
  // Parameters answered to PARAM_REQUEST_READ, over the defaults of a well set-up ArduPlane
  // (default_autopilot_params()); nullopt removes one (an older firmware's missing name).
  std::map<std::string, std::optional<float>> param_overrides;
};

// The parameters of an ArduPlane set up for orthonav on GPS1 and SERIAL2 at 921600 baud.
std::map<std::string, float> default_autopilot_params();

// Runs the flight (blocking, real time) and writes out_dir/score.json, gps_input.csv, truth.csv,
// statustext.csv. Returns the score. Throws std::runtime_error / SimError for bad options.
nlohmann::json run_autopilot_sim(const AutopilotSimConfig& config, const std::atomic<bool>& stop);

// --- scoring (pure; tested on its own) ---
struct ReceivedFix {
  double t_s = 0.0;           // sim time of arrival
  double error_m = 0.0;       // against the truth at arrival
  double horiz_accuracy_m = 0.0;
  double age_ms = 0.0;        // arrival wall clock minus the message's GPS time (NaN: no GPS time)
  int fix_type = 0;
  int satellites = 0;
};
struct Outage {
  double start_s = 0.0, end_s = 0.0;
};
// score.json: the replay keys (frames = messages scored, coverage, within_*, median_m, rmse_m,
// max_m, calib_1x/2x) computed over GPS_INPUT, plus rate, inter-arrival gaps outside outages, the
// message age, and for each outage how long GPS_INPUT went on and how soon it came back.
nlohmann::json score_gps_input(const std::vector<ReceivedFix>& fixes, const std::vector<Outage>& outages,
                               double from_s, double to_s);

}  // namespace orthonav::autopilot_sim
