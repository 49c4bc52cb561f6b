// Routes for the simulated flight: the route-file format, a coverage map (how far a ground point is
// from missing imagery), and the automatic planner that flies candidate routes and keeps one whose
// every camera footprint stays over valid imagery.
//
// Route file (CSV, UTF-8): a header line `lat_deg,lon_deg` or `lat_deg,lon_deg,alt_agl_m`, then one
// waypoint per line in flight order. `#` starts a comment (whole line or after the values); blank
// lines are ignored. lat/lon in WGS84 degrees, alt_agl_m in metres above the flat ground (optional
// per line when the header has the column: empty = the flight's default altitude). The aircraft
// starts at the first waypoint heading for the second and repeats the route when it ends.
// Errors name file:line:column.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "geo/camera_model.hpp"
#include "geo/geo.hpp"
#include "maps/geo_raster.hpp"
#include "sim/random.hpp"
#include "sim/trajectory.hpp"

namespace orthonav::sim {

struct Waypoint {
  geo::LatLon position;
  std::optional<double> alt_agl_m;  // empty = the flight's default altitude
  double orbit_radius_m = 0.0;      // > 0: orbit this point (see PlanItem)
  double orbit_turns = 0.0;
};

std::vector<Waypoint> parse_route_file(const std::filesystem::path& file);
// Same format from text; `name` is used in error messages.
std::vector<Waypoint> parse_route_text(const std::string& text, const std::string& name);

// Route in the local frame (horizontal) with altitudes resolved.
std::vector<PlanItem> to_plan(const std::vector<Waypoint>& route, const geo::LocalFrame& frame, double default_alt_agl_m);

// Distance from ground points to the nearest place where any of the rasters lacks imagery, on a
// grid of about `cell_m`. Outside a raster counts as no imagery.
class CoverageMap {
 public:
  explicit CoverageMap(const std::vector<const maps::GeoRaster*>& rasters, double cell_m = 10.0);

  // Clearance in metres (conservative by about one cell; 0 where there is no imagery).
  void clearance_m(const std::vector<geo::LatLon>& points, std::vector<double>& out) const;
  double clearance_m(const geo::LatLon& p) const;
  double max_clearance_m() const { return max_clearance_m_; }
  // A random point whose clearance is at least `min_clearance_m`; nullopt when there is none.
  std::optional<geo::LatLon> sample_point(Rng& rng, double min_clearance_m) const;

 private:
  struct Layer {
    const maps::GeoRaster* raster;
    int factor;        // raster pixels per grid cell
    double cell_m;     // ground size of a cell
    cv::Mat dist_m;    // CV_32F, clearance at cell centres (with a one-cell border of zeros)
  };
  std::vector<Layer> layers_;
  double max_clearance_m_ = 0.0;
};

// Everything that decides how the aircraft flies, shared by the planner and the simulator so
// that the route the planner verified is exactly the flight that is simulated.
struct FlightSetup {
  FlightParams params;
  double alt_agl_m = 400.0;
  double ground_elevation_m = 0.0;
  double duration_s = 180.0;
  double imu_rate_hz = 200.0;
  geo::CameraModel camera;
  std::vector<double> frame_times_s;
};

// The local frame of a flight: origin at the first waypoint, on the ground.
geo::LocalFrame flight_frame(const std::vector<Waypoint>& route, double ground_elevation_m);
Trajectory fly_route(const std::vector<Waypoint>& route, const FlightSetup& setup);

struct FootprintCheck {
  int frames_checked = 0;
  int frames_outside = 0;            // frames with a probed ground point lacking imagery
  double min_clearance_m = 1e300;    // over all probed points
  int first_bad_frame = -1;
};
// Probes a grid of pixels of every frame (at setup.frame_times_s) on the ground.
FootprintCheck check_footprints(const Trajectory& trajectory, const geo::LocalFrame& frame, const FlightSetup& setup,
                                const CoverageMap& coverage, double margin_m = 0.0);

// Horizontal distance from the aircraft to the farthest ground point in view, flying level
// (bank 0) or banked, at the given height.
double footprint_reach_m(const geo::CameraModel& camera, double height_m, double bank_rad, double pitch_rad);

struct PlannedRoute {
  std::vector<Waypoint> route;
  GuidanceParams guidance;  // fly the route with these (the planner may have limited the bank)
  int attempts = 0;
};

// Seeded automatic route: legs of 300-1000 m with 90 deg and 180 deg turns and, for flights long
// enough, a full orbit; long enough for the whole duration, every frame's footprint over valid
// imagery with `margin_m` to spare (verified by flying it). On small maps the planner lowers the
// bank it commands (a banked nadir camera looks far to the side). Throws SimError when the map is
// too small for the footprint.
PlannedRoute plan_automatic_route(const CoverageMap& coverage, const FlightSetup& setup, uint64_t seed,
                                  double margin_m = 15.0);

}  // namespace orthonav::sim
