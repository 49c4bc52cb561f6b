#include "service/gps_mapping.hpp"

namespace orthonav::service {

std::optional<fc::GpsOutput> to_gps_output(const estimation::eskf::GpsOutputSnapshot& s, bool send_vertical_velocity) {
  if (!s.valid) return std::nullopt;
  fc::GpsOutput o;
  o.lat_deg = s.position.lat_deg;
  o.lon_deg = s.position.lon_deg;
  o.alt_msl_m = s.position.alt_m;
  o.horiz_accuracy_m = s.horiz_accuracy_m;
  o.hdop = s.hdop;
  o.vdop = s.vdop;
  o.fix_type = static_cast<uint8_t>(s.fix_type);
  o.satellites_visible = static_cast<uint8_t>(s.satellites_visible);
  o.vn_mps = s.v_ned_mps.x();
  o.ve_mps = s.v_ned_mps.y();
  if (send_vertical_velocity) o.vd_mps = s.v_ned_mps.z();
  o.speed_accuracy_mps = s.speed_accuracy_mps;
  o.vert_accuracy_m = s.vert_accuracy_m;
  return o;
}

}  // namespace orthonav::service
