// How an estimate becomes what the autopilot is told: the confidence level (E5) chosen from the
// estimate's source and uncertainty, the GPS_INPUT fields for it, and the cheap extrapolation from
// the latest published estimate to "now" that the GPS_INPUT timer runs (no locks, no allocation).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

#include "fc/gps_input.hpp"

namespace orthonav::service {

// gps_conf values sent as NAMED_VALUE_FLOAT (L5: 1 HIGH .. 4 VERY_LOW; 5 MANUAL; 0 no estimate).
enum class Confidence : uint8_t { kNone = 0, kHigh = 1, kMedium = 2, kLow = 3, kVeryLow = 4, kManual = 5 };
const char* to_string(Confidence c);

enum class Source : uint8_t { kUnknown, kInit, kDeadReckoning, kVisualOdometry, kSatellite, kHint };
Source parse_source(std::string_view s);  // the estimator's NavEstimate::source strings

// What the estimate thread publishes for the GPS_INPUT timer: trivially copyable.
struct NavSnapshot {
  double t_s = 0.0;  // estimate time on our clock
  bool valid = false;
  double lat_deg = 0.0, lon_deg = 0.0, alt_msl_m = 0.0;
  double vn_mps = 0.0, ve_mps = 0.0, vd_mps = 0.0;
  double horiz_sigma_m = 0.0;
  double speed_sigma_mps = 0.0;  // growth rate of horiz_sigma_m: how wrong the velocity may be
  Source source = Source::kUnknown;
};

struct NavPolicyConfig {
  double hdop_per_m = 0.2;           // hdop = accuracy x this (5 m of accuracy per unit HDOP), clamped
  double invalid_after_s = 3.0;      // no new estimate for this long (IMU stream stopped): send nothing
  double min_speed_accuracy_mps = 0.5;
  bool send_vertical_velocity = false;  // the baseline holds height from the barometer: its vd is not a measurement
};

struct Level {
  Confidence confidence;
  uint8_t fix_type;
  uint8_t satellites;
};
// E5: HIGH <=20 m fix 3 / 12 sats, MEDIUM <=50 m 3 / 8, LOW <=100 m 2 / 4, VERY LOW 1 / 1, MANUAL 3 / 6.
// Only satellite-anchored estimates may be HIGH; dead reckoning and VO are at best MEDIUM.
Level level_for(Source source, double horiz_sigma_m);

// The GPS_INPUT content valid at now_t_s, or nullopt when there is nothing trustworthy to send.
std::optional<fc::GpsOutput> gps_output_at(const NavSnapshot& snap, double now_t_s, const NavPolicyConfig& cfg);

}  // namespace orthonav::service
