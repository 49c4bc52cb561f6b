#include "fc/ingest.hpp"

#include <cmath>

#include "mavlink/messages.hpp"

namespace orthonav::fc {

namespace {
constexpr double kG = 9.80665;
// Beyond these the sample is broken, not extreme: ArduPilot's IMUs saturate at 16 g and 2000 deg/s.
constexpr double kMaxAccelMps2 = 1000.0;
constexpr double kMaxGyroRadps = 50.0;
// A time_usec this large is Unix time (after 2001), not time since boot.
constexpr uint64_t kUnixThresholdUs = 1'000'000'000'000'000ULL;

bool vec_ok(const std::array<double, 3>& v, double lim) {
  for (double x : v)
    if (!std::isfinite(x) || std::fabs(x) > lim) return false;
  return true;
}
}  // namespace

double SensorIngest::local_time(double boot_s, double arrival_t_s, double& last_t_s) {
  if (clock_.add(boot_s, arrival_t_s)) {
    resets_.inc();
    last_imu_t_s_ = last_att_t_s_ = last_alt_t_s_ = last_baro_t_s_ = -1e300;
  }
  double t = clock_.to_local_t_s(boot_s).value_or(arrival_t_s);
  if (t > arrival_t_s) {
    t = arrival_t_s;
    clamped_.inc();
  }
  if (t < last_t_s) {
    t = last_t_s;
    clamped_.inc();
  }
  last_t_s = t;
  boot_offset_s_.store(clock_.offset_s().value_or(0.0), std::memory_order_relaxed);
  return t;
}

void SensorIngest::imu(const ImuSample& s, int rank, double arrival_t_s) {
  // Use the best IMU message the autopilot sends; lower-ranked ones are redundant while it flows.
  if (rank > imu_rank_ && arrival_t_s - imu_rank_seen_t_s_ < 1.0) {
    imu_redundant_.inc();
    return;
  }
  if (!vec_ok(s.accel_mps2, kMaxAccelMps2) || !vec_ok(s.gyro_radps, kMaxGyroRadps)) {
    imu_dropped_.inc();
    return;
  }
  imu_rank_ = rank;
  imu_rank_seen_t_s_ = arrival_t_s;
  imu_msgid_.set(s.msgid);
  imu_.inc();
  if (cb_.on_imu) cb_.on_imu(s);
}

void SensorIngest::on_frame(const mavlink::Frame& f, const TimeSample& arrival) {
  using namespace mavlink;
  const double at = to_t_s(arrival.mono);
  switch (f.msgid) {
    case HighresImu::kId: {
      const auto m = *f.as<HighresImu>();
      // fields_updated 0 is what senders that do not fill it send; otherwise accel and gyro must be fresh.
      if (m.fields_updated != 0 && (m.fields_updated & 0x3F) != 0x3F) {
        imu_dropped_.inc();
        return;
      }
      if (m.id != 0) return;  // a secondary IMU
      ImuSample s;
      if (m.time_usec >= kUnixThresholdUs) {
        s.t_s = at - (static_cast<double>(to_unix_us(arrival.wall)) - static_cast<double>(m.time_usec)) * 1e-6;
        s.t_s = std::min(s.t_s, at);
      } else {
        s.t_s = local_time(static_cast<double>(m.time_usec) * 1e-6, at, last_imu_t_s_);
      }
      s.accel_mps2 = {m.xacc, m.yacc, m.zacc};
      s.gyro_radps = {m.xgyro, m.ygyro, m.zgyro};
      s.msgid = HighresImu::kId;
      imu(s, 0, at);
      return;
    }
    case ScaledImu::kId: {
      const auto m = *f.as<ScaledImu>();
      ImuSample s;
      s.t_s = local_time(m.time_boot_ms * 1e-3, at, last_imu_t_s_);
      s.accel_mps2 = {m.xacc * 1e-3 * kG, m.yacc * 1e-3 * kG, m.zacc * 1e-3 * kG};  // mG
      s.gyro_radps = {m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3};           // mrad/s
      s.msgid = ScaledImu::kId;
      imu(s, 1, at);
      return;
    }
    case RawImu::kId: {
      const auto m = *f.as<RawImu>();
      if (m.id != 0) return;
      ImuSample s;
      // ArduPilot fills RAW_IMU with scaled values: mG and mrad/s, time since boot in us.
      s.t_s = local_time(static_cast<double>(m.time_usec) * 1e-6, at, last_imu_t_s_);
      s.accel_mps2 = {m.xacc * 1e-3 * kG, m.yacc * 1e-3 * kG, m.zacc * 1e-3 * kG};
      s.gyro_radps = {m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3};
      s.msgid = RawImu::kId;
      imu(s, 2, at);
      return;
    }
    case Attitude::kId: {
      const auto m = *f.as<Attitude>();
      constexpr double kTwoPi = 6.283185307179586;
      if (!std::isfinite(m.roll) || !std::isfinite(m.pitch) || !std::isfinite(m.yaw) || std::fabs(m.roll) > kTwoPi ||
          std::fabs(m.pitch) > kTwoPi / 2 || std::fabs(m.yaw) > kTwoPi) {
        att_dropped_.inc();
        return;
      }
      AttitudeSample s{local_time(m.time_boot_ms * 1e-3, at, last_att_t_s_), m.roll, m.pitch, m.yaw};
      if (const double lag = at - s.t_s; lag >= 0.0 && lag < 1.0) {
        const double mean = arrival_lag_s_.load(std::memory_order_relaxed);
        arrival_lag_s_.store(have_arrival_lag_ ? mean + 0.05 * (lag - mean) : lag, std::memory_order_relaxed);
        have_arrival_lag_ = true;
      }
      att_.inc();
      if (cb_.on_attitude) cb_.on_attitude(s);
      return;
    }
    case GlobalPositionInt::kId: {
      const auto m = *f.as<GlobalPositionInt>();
      const double t = local_time(m.time_boot_ms * 1e-3, at, last_alt_t_s_);
      const double alt_m = m.alt * 1e-3;
      if (alt_m >= -1000.0 && alt_m <= 30000.0) {
        alt_.inc();
        if (cb_.on_altitude) cb_.on_altitude({t, alt_m, GlobalPositionInt::kId});
      } else {
        alt_dropped_.inc();
      }
      AutopilotFix fix;
      fix.t_s = t;
      fix.lat_deg = m.lat * 1e-7;
      fix.lon_deg = m.lon * 1e-7;
      fix.alt_msl_m = alt_m;
      fix.has_velocity = true;
      fix.v_ned_mps = {m.vx * 1e-2, m.vy * 1e-2, m.vz * 1e-2};
      fix.msgid = GlobalPositionInt::kId;
      // lat = lon = 0 is what an autopilot without a position sends.
      if ((m.lat == 0 && m.lon == 0) || std::fabs(fix.lat_deg) > 90 || std::fabs(fix.lon_deg) > 180 ||
          alt_m < -1000.0 || alt_m > 30000.0) {
        fixes_rejected_.inc();
        return;
      }
      fixes_.inc();
      if (cb_.on_fix) cb_.on_fix(fix);
      return;
    }
    case VfrHud::kId: {
      const auto m = *f.as<VfrHud>();
      if (!std::isfinite(m.alt) || m.alt < -1000.0f || m.alt > 30000.0f) {
        alt_dropped_.inc();
        return;
      }
      double t = at;  // VFR_HUD has no time stamp
      if (t < last_alt_t_s_) t = last_alt_t_s_;
      last_alt_t_s_ = t;
      alt_.inc();
      if (cb_.on_altitude) cb_.on_altitude({t, static_cast<double>(m.alt), VfrHud::kId});
      return;
    }
    case GpsRawInt::kId: {
      const auto m = *f.as<GpsRawInt>();
      AutopilotFix fix;
      // time_usec is Unix or boot time depending on the GPS; arrival time is close enough for a start-up fix.
      fix.t_s = at;
      fix.lat_deg = m.lat * 1e-7;
      fix.lon_deg = m.lon * 1e-7;
      fix.alt_msl_m = m.alt * 1e-3;
      fix.gps_fix_type = m.fix_type;
      fix.msgid = GpsRawInt::kId;
      if (m.h_acc > 0) fix.sigma_h_m = m.h_acc * 1e-3;
      if (m.vel != UINT16_MAX && m.cog != UINT16_MAX) {
        const double v = m.vel * 1e-2, cog = m.cog * 1e-2 * 3.141592653589793 / 180.0;
        fix.has_velocity = true;
        fix.v_ned_mps = {v * std::cos(cog), v * std::sin(cog), 0.0};
      }
      if (m.fix_type < 3 || (m.lat == 0 && m.lon == 0) || std::fabs(fix.lat_deg) > 90 || std::fabs(fix.lon_deg) > 180 ||
          fix.alt_msl_m < -1000.0 || fix.alt_msl_m > 30000.0) {
        fixes_rejected_.inc();
        return;
      }
      fixes_.inc();
      if (cb_.on_fix) cb_.on_fix(fix);
      return;
    }
    case ScaledPressure::kId: {
      const auto m = *f.as<ScaledPressure>();
      // ISA troposphere: h = 44330.77 m * (1 - (p / 1013.25 hPa)^0.190263).
      if (!std::isfinite(m.press_abs) || m.press_abs < 10.0f || m.press_abs > 1200.0f) {
        baro_dropped_.inc();
        return;
      }
      const double h = 44330.77 * (1.0 - std::pow(static_cast<double>(m.press_abs) / 1013.25, 0.190263));
      baro_.inc();
      if (cb_.on_baro) cb_.on_baro({local_time(m.time_boot_ms * 1e-3, at, last_baro_t_s_), h});
      return;
    }
    case SimState::kId: {
      const auto m = *f.as<SimState>();
      SimPoseSample p;
      p.t_s = at - arrival_lag_s_.load(std::memory_order_relaxed);  // when it was sent, about
      // SITL fills the float lat/lon scaled like degE7: the _int extension fields are the reliable ones.
      p.lat_deg = m.lat_int != 0 ? m.lat_int * 1e-7 : static_cast<double>(m.lat);
      p.lon_deg = m.lon_int != 0 ? m.lon_int * 1e-7 : static_cast<double>(m.lon);
      p.has_alt = true;
      p.alt_msl_m = m.alt;
      p.roll_rad = m.roll;
      p.pitch_rad = m.pitch;
      p.yaw_rad = m.yaw;
      p.has_velocity = true;
      p.v_ned_mps = {m.vn, m.ve, m.vd};
      p.has_body_rate = true;
      p.body_rate_radps = {m.xgyro, m.ygyro, m.zgyro};
      p.msgid = SimState::kId;
      if (!std::isfinite(p.lat_deg) || !std::isfinite(p.lon_deg) || std::fabs(p.lat_deg) > 90 ||
          std::fabs(p.lon_deg) > 180 || !std::isfinite(p.alt_msl_m) || !std::isfinite(p.roll_rad) ||
          !std::isfinite(p.pitch_rad) || !std::isfinite(p.yaw_rad) || !vec_ok(p.v_ned_mps, 500.0) ||
          !vec_ok(p.body_rate_radps, 100.0)) {
        sim_pose_dropped_.inc();
        return;
      }
      last_sim_state_t_s_ = at;
      sim_pose_.inc();
      if (cb_.on_sim_pose) cb_.on_sim_pose(p);
      return;
    }
    case Simstate::kId: {
      if (at - last_sim_state_t_s_ < 1.0) return;  // SIM_STATE has the altitude too: prefer it
      const auto m = *f.as<Simstate>();
      SimPoseSample p;
      p.t_s = at - arrival_lag_s_.load(std::memory_order_relaxed);  // when it was sent, about
      p.lat_deg = m.lat * 1e-7;
      p.lon_deg = m.lng * 1e-7;
      p.roll_rad = m.roll;
      p.pitch_rad = m.pitch;
      p.yaw_rad = m.yaw;
      p.msgid = Simstate::kId;
      if (std::fabs(p.lat_deg) > 90 || std::fabs(p.lon_deg) > 180 || !std::isfinite(p.roll_rad) ||
          !std::isfinite(p.pitch_rad) || !std::isfinite(p.yaw_rad)) {
        sim_pose_dropped_.inc();
        return;
      }
      sim_pose_.inc();
      if (cb_.on_sim_pose) cb_.on_sim_pose(p);
      return;
    }
    case NamedValueFloat::kId: {
      const auto m = *f.as<NamedValueFloat>();
      std::string name(m.name.begin(), m.name.end());
      name = name.substr(0, name.find('\0'));
      if (cb_.on_named_value && std::isfinite(m.value)) cb_.on_named_value(name, m.value, at);
      return;
    }
    case EkfStatusReport::kId: {
      const auto m = *f.as<EkfStatusReport>();
      if (cb_.on_ekf_status) cb_.on_ekf_status({at, m.flags});
      return;
    }
    default:
      return;
  }
}

IngestStats SensorIngest::stats() const {
  IngestStats s;
  s.imu = imu_.get();
  s.imu_dropped = imu_dropped_.get();
  s.imu_redundant = imu_redundant_.get();
  s.attitude = att_.get();
  s.attitude_dropped = att_dropped_.get();
  s.altitude = alt_.get();
  s.altitude_dropped = alt_dropped_.get();
  s.fixes = fixes_.get();
  s.fixes_rejected = fixes_rejected_.get();
  s.baro = baro_.get();
  s.baro_dropped = baro_dropped_.get();
  s.sim_pose = sim_pose_.get();
  s.sim_pose_dropped = sim_pose_dropped_.get();
  s.clamped_time = clamped_.get();
  s.clock_resets = resets_.get();
  s.imu_msgid = static_cast<uint32_t>(imu_msgid_.get());
  s.boot_offset_s = boot_offset_s_.load(std::memory_order_relaxed);
  s.arrival_lag_s = arrival_lag_s_.load(std::memory_order_relaxed);
  return s;
}

}  // namespace orthonav::fc
