#include "fc/gps_time.hpp"

namespace orthonav::fc {

std::optional<GpsTime> gps_time_from_unix_us(int64_t unix_us, int leap_seconds) {
  const int64_t gps_ms = unix_us / 1000 - kGpsEpochUnixS * 1000 + static_cast<int64_t>(leap_seconds) * 1000;
  if (gps_ms < 0) return std::nullopt;
  const int64_t week = gps_ms / kWeekMs;
  if (week > 0xFFFF) return std::nullopt;
  return GpsTime{static_cast<uint16_t>(week), static_cast<uint32_t>(gps_ms % kWeekMs)};
}

}  // namespace orthonav::fc
