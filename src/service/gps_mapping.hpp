// The filter's GPS_INPUT snapshot in the autopilot's terms: a thin, lossless mapping (the fields,
// fix_type and satellites come from the filter's output predictor, E5), nothing decided here.
#pragma once

#include <optional>

#include "estimation/eskf_output.hpp"
#include "fc/gps_input.hpp"

namespace orthonav::service {

// nullopt when the snapshot is not a valid estimate (GPS_INPUT then stops, by design).
// Vertical velocity is left out unless asked for: height comes from the barometer, so the
// filter's vd is not an independent measurement the autopilot should fuse.
std::optional<fc::GpsOutput> to_gps_output(const estimation::eskf::GpsOutputSnapshot& s, bool send_vertical_velocity);

}  // namespace orthonav::service
