// GPS time for GPS_INPUT: week number and milliseconds of week, from a Unix time. GPS time counts
// from 1980-01-06T00:00:00Z without leap seconds, so it runs ahead of UTC by the leap seconds
// inserted since (18 s since 2017-01-01; no new one has been announced).
#pragma once

#include <cstdint>
#include <optional>

namespace orthonav::fc {

inline constexpr int kGpsLeapSeconds = 18;
inline constexpr int64_t kGpsEpochUnixS = 315964800;  // 1980-01-06T00:00:00Z
inline constexpr int64_t kWeekMs = 7LL * 24 * 3600 * 1000;

struct GpsTime {
  uint16_t week = 0;
  uint32_t ms_of_week = 0;
};

// nullopt for times before the GPS epoch (a system clock that was never set).
std::optional<GpsTime> gps_time_from_unix_us(int64_t unix_us, int leap_seconds = kGpsLeapSeconds);

}  // namespace orthonav::fc
