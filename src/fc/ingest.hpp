// Turns the autopilot's sensor messages into samples on our clock and in SI units: IMU
// (HIGHRES_IMU preferred, else SCALED_IMU, else RAW_IMU in ArduPilot's mG / mrad/s), ATTITUDE,
// altitudes above mean sea level (GLOBAL_POSITION_INT and VFR_HUD, each tagged with its message id: the
// service chooses), barometric pressure
// altitude (SCALED_PRESSURE), the start-up fix (GLOBAL_POSITION_INT / GPS_RAW_INT), the autopilot
// EKF's status and, from a simulator, the true pose (SIM_STATE / SIMSTATE). Non-finite or
// out-of-range samples are dropped and counted.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>

#include "fc/boot_clock.hpp"
#include "fc/clock.hpp"
#include "fc/counters.hpp"
#include "mavlink/frame.hpp"

namespace orthonav::fc {

struct ImuSample {
  double t_s = 0.0;
  std::array<double, 3> gyro_radps{};  // body FRD
  std::array<double, 3> accel_mps2{};  // specific force, body FRD
  uint32_t msgid = 0;
};

struct AttitudeSample {
  double t_s = 0.0;
  double roll_rad = 0.0, pitch_rad = 0.0, yaw_rad = 0.0;
};

struct AltitudeSample {
  double t_s = 0.0;
  double alt_msl_m = 0.0;
  uint32_t msgid = 0;
};

// Barometric pressure altitude (ISA) from SCALED_PRESSURE: offset from MSL by the weather, so the
// service references it to a known altitude at start.
struct BaroSample {
  double t_s = 0.0;
  double pressure_alt_m = 0.0;
};

// The simulator's true pose (ArduPilot SITL: SIM_STATE, msg 108, with altitude and velocity; SIMSTATE,
// msg 164, attitude and position only). Carries no time stamp: stamped on arrival.
struct SimPoseSample {
  double t_s = 0.0;
  double lat_deg = 0.0, lon_deg = 0.0;
  bool has_alt = false;
  double alt_msl_m = 0.0;
  double roll_rad = 0.0, pitch_rad = 0.0, yaw_rad = 0.0;
  bool has_velocity = false;
  std::array<double, 3> v_ned_mps{};
  bool has_body_rate = false;  // SIM_STATE's xgyro/ygyro/zgyro: the true body rate, rad/s
  std::array<double, 3> body_rate_radps{};
  uint32_t msgid = 0;
};

// EKF_STATUS_REPORT flags (EKF_STATUS_FLAGS): whether the autopilot's position is absolute.
struct EkfStatusSample {
  double t_s = 0.0;
  uint16_t flags = 0;
  bool horiz_abs() const { return (flags & 16u) != 0 && (flags & 128u) == 0; }  // POS_HORIZ_ABS, not CONST_POS_MODE
};

// The autopilot's own position, for initialising the estimator at start-up.
struct AutopilotFix {
  double t_s = 0.0;
  double lat_deg = 0.0, lon_deg = 0.0, alt_msl_m = 0.0;
  bool has_velocity = false;
  std::array<double, 3> v_ned_mps{};
  double sigma_h_m = -1.0;  // < 0: not reported
  uint8_t gps_fix_type = 0; // GPS_RAW_INT only
  uint32_t msgid = 0;
};

struct IngestCallbacks {
  std::function<void(const ImuSample&)> on_imu;
  std::function<void(const AttitudeSample&)> on_attitude;
  std::function<void(const AltitudeSample&)> on_altitude;
  std::function<void(const AutopilotFix&)> on_fix;
  std::function<void(const BaroSample&)> on_baro;
  std::function<void(const SimPoseSample&)> on_sim_pose;
  std::function<void(const EkfStatusSample&)> on_ekf_status;
  // NAMED_VALUE_FLOAT from the autopilot (a simulator says "sim_cloud" = 1 while its camera sees cloud).
  std::function<void(const std::string& name, float value, double t_s)> on_named_value;
};

struct IngestStats {
  uint64_t imu = 0, imu_dropped = 0, imu_redundant = 0;
  uint64_t attitude = 0, attitude_dropped = 0;
  uint64_t altitude = 0, altitude_dropped = 0;
  uint64_t fixes = 0, fixes_rejected = 0;
  uint64_t baro = 0, baro_dropped = 0;
  uint64_t sim_pose = 0, sim_pose_dropped = 0;
  uint64_t clamped_time = 0;  // sample stamped in the future or before its predecessor
  uint64_t clock_resets = 0;  // autopilot reboots seen
  uint32_t imu_msgid = 0;     // IMU message in use
  double boot_offset_s = 0.0;
  double arrival_lag_s = 0.0;  // how late ATTITUDE arrives beyond the delay-free offset (recent mean)
};

class SensorIngest {
 public:
  explicit SensorIngest(IngestCallbacks cb) : cb_(std::move(cb)) {}
  // Frames from the autopilot only. `arrival` is when the bytes were read.
  void on_frame(const mavlink::Frame& f, const TimeSample& arrival);
  IngestStats stats() const;

 private:
  // Our time for an autopilot boot time; clamps to arrival and to the stream's last sample.
  double local_time(double boot_s, double arrival_t_s, double& last_t_s);
  void imu(const ImuSample& s, int rank, double arrival_t_s);

  IngestCallbacks cb_;
  BootClockOffset clock_;
  double last_imu_t_s_ = -1e300, last_att_t_s_ = -1e300, last_alt_t_s_ = -1e300, last_baro_t_s_ = -1e300;
  double last_sim_state_t_s_ = -1e300;
  int imu_rank_ = 99;
  double imu_rank_seen_t_s_ = -1e300;
  Counter imu_, imu_dropped_, imu_redundant_, att_, att_dropped_, alt_, alt_dropped_, fixes_, fixes_rejected_,
      clamped_, resets_, imu_msgid_, baro_, baro_dropped_, sim_pose_, sim_pose_dropped_;
  std::atomic<double> boot_offset_s_{0.0};
  // The recent mean of how late ATTITUDE (stamped when it is sent) arrives beyond the delay-free
  // offset: a simulator's pose (SIM_STATE, SIMSTATE) has no stamp of its own, and was taken about
  // this long before it arrived (a loaded simulator sends late, tens of ms).
  std::atomic<double> arrival_lag_s_{0.0};
  bool have_arrival_lag_ = false;
};

}  // namespace orthonav::fc
