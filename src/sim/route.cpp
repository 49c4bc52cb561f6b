#include "sim/route.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "geo/attitude.hpp"
#include "sim/camera.hpp"
#include "sim/sim_error.hpp"

namespace orthonav::sim {

namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void route_error(const std::string& name, int line, int column, const std::string& problem) {
  throw SimError(name + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " + problem);
}

struct Field {
  std::string text;
  int column;  // 1-based
};

std::vector<Field> split_fields(const std::string& line) {
  std::vector<Field> out;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    const size_t end = comma == std::string::npos ? line.size() : comma;
    size_t a = start, b = end;
    while (a < b && std::isspace(static_cast<unsigned char>(line[a]))) ++a;
    while (b > a && std::isspace(static_cast<unsigned char>(line[b - 1]))) --b;
    out.push_back({line.substr(a, b - a), static_cast<int>(a) + 1});
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

double parse_number(const Field& f, const std::string& name, int line, const char* what) {
  double v = 0.0;
  const char* first = f.text.data();
  const char* last = first + f.text.size();
  if (*first == '+') ++first;
  const auto [ptr, ec] = std::from_chars(first, last, v);
  if (f.text.empty() || ec != std::errc() || ptr != last || !std::isfinite(v)) {
    route_error(name, line, f.column, "'" + f.text + "' is not a number (" + what + ")");
  }
  return v;
}

}  // namespace

std::vector<Waypoint> parse_route_text(const std::string& text, const std::string& name) {
  std::istringstream in(text);
  std::string raw;
  int line_no = 0;
  bool have_header = false, has_alt = false;
  std::vector<Waypoint> route;
  while (std::getline(in, raw)) {
    ++line_no;
    if (!raw.empty() && raw.back() == '\r') raw.pop_back();
    if (line_no == 1 && raw.size() >= 3 && static_cast<unsigned char>(raw[0]) == 0xEF) raw.erase(0, 3);  // UTF-8 BOM
    const size_t hash = raw.find('#');
    const std::string line = hash == std::string::npos ? raw : raw.substr(0, hash);
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    const std::vector<Field> fields = split_fields(line);
    if (!have_header) {
      const bool ok2 = fields.size() == 2, ok3 = fields.size() == 3;
      if ((!ok2 && !ok3) || fields[0].text != "lat_deg" || fields[1].text != "lon_deg" ||
          (ok3 && fields[2].text != "alt_agl_m")) {
        route_error(name, line_no, 1, "expected the header 'lat_deg,lon_deg' or 'lat_deg,lon_deg,alt_agl_m'");
      }
      have_header = true;
      has_alt = ok3;
      continue;
    }
    const size_t expected = has_alt ? 3 : 2;
    if (fields.size() != expected && !(has_alt && fields.size() == 2)) {
      const int col = fields.size() > expected ? fields[expected].column : static_cast<int>(line.size()) + 1;
      route_error(name, line_no, col,
                  "expected " + std::to_string(expected) + " comma-separated values, found " + std::to_string(fields.size()));
    }
    Waypoint wp;
    wp.position.lat_deg = parse_number(fields[0], name, line_no, "latitude in degrees");
    wp.position.lon_deg = parse_number(fields[1], name, line_no, "longitude in degrees");
    if (std::abs(wp.position.lat_deg) > 90.0) route_error(name, line_no, fields[0].column, "latitude must be in [-90, 90]");
    if (std::abs(wp.position.lon_deg) > 180.0) route_error(name, line_no, fields[1].column, "longitude must be in [-180, 180]");
    if (fields.size() == 3 && !fields[2].text.empty()) {
      const double alt = parse_number(fields[2], name, line_no, "altitude above ground in metres");
      if (!(alt >= 20.0 && alt <= 5000.0)) {
        route_error(name, line_no, fields[2].column, "altitude above ground must be between 20 and 5000 m");
      }
      wp.alt_agl_m = alt;
    }
    route.push_back(wp);
  }
  if (!have_header) route_error(name, 1, 1, "empty route file; expected the header 'lat_deg,lon_deg[,alt_agl_m]'");
  if (route.size() < 2) route_error(name, line_no, 1, "a route needs at least two waypoints");
  return route;
}

std::vector<Waypoint> parse_route_file(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw SimError(file.string() + ":0:0: cannot open the route file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return parse_route_text(ss.str(), file.string());
}

std::vector<PlanItem> to_plan(const std::vector<Waypoint>& route, const geo::LocalFrame& frame, double default_alt_agl_m) {
  std::vector<PlanItem> plan;
  plan.reserve(route.size());
  for (const Waypoint& wp : route) {
    const Eigen::Vector3d ned = frame.to_ned({wp.position.lat_deg, wp.position.lon_deg, frame.origin().alt_m});
    PlanItem it;
    it.ne_m = ned.head<2>();
    it.alt_agl_m = wp.alt_agl_m.value_or(default_alt_agl_m);
    it.orbit_radius_m = wp.orbit_radius_m;
    it.orbit_turns = wp.orbit_turns;
    plan.push_back(it);
  }
  return plan;
}

// ---------------------------------------------------------------------------------------------
CoverageMap::CoverageMap(const std::vector<const maps::GeoRaster*>& rasters, double cell_m) {
  if (rasters.empty()) throw SimError("coverage map needs at least one raster");
  for (const maps::GeoRaster* r : rasters) {
    Layer layer;
    layer.raster = r;
    layer.factor = std::max(1, static_cast<int>(std::lround(cell_m / r->native_gsd_m())));
    layer.cell_m = layer.factor * r->native_gsd_m();
    const cv::Mat& valid = r->valid_mask();
    const cv::Size cells((valid.cols + layer.factor - 1) / layer.factor, (valid.rows + layer.factor - 1) / layer.factor);
    cv::Mat small;
    cv::resize(valid, small, cells, 0, 0, cv::INTER_AREA);
    // A cell counts only if all its pixels have imagery; outside the raster is a border of no imagery.
    cv::Mat full = small >= 255;
    cv::Mat padded;
    cv::copyMakeBorder(full, padded, 1, 1, 1, 1, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::Mat dist;
    cv::distanceTransform(padded, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    // Conservative: centre-to-centre distance less the half cell to the invalid cell's edge and the
    // up to 0.71 cell a query point can lie off its cell centre.
    dist = (dist - 1.25) * layer.cell_m;
    cv::max(dist, 0.0, layer.dist_m);
    double mx = 0.0;
    cv::minMaxLoc(layer.dist_m, nullptr, &mx);
    max_clearance_m_ = layers_.empty() ? mx : std::min(max_clearance_m_, mx);
    layers_.push_back(layer);
  }
}

void CoverageMap::clearance_m(const std::vector<geo::LatLon>& points, std::vector<double>& out) const {
  out.assign(points.size(), 1e300);
  std::vector<cv::Point2d> px;
  for (const Layer& l : layers_) {
    l.raster->pixels_at(points, px);
    for (size_t i = 0; i < points.size(); ++i) {
      double c = 0.0;
      if (std::isfinite(px[i].x) && std::isfinite(px[i].y)) {
        const int cx = static_cast<int>(std::lround(px[i].x / l.factor - 0.5 * (l.factor - 1) / l.factor)) + 1;
        const int cy = static_cast<int>(std::lround(px[i].y / l.factor - 0.5 * (l.factor - 1) / l.factor)) + 1;
        if (cx >= 0 && cy >= 0 && cx < l.dist_m.cols && cy < l.dist_m.rows) c = l.dist_m.at<float>(cy, cx);
      }
      out[i] = std::min(out[i], c);
    }
  }
}

double CoverageMap::clearance_m(const geo::LatLon& p) const {
  std::vector<double> out;
  clearance_m({p}, out);
  return out[0];
}

std::optional<geo::LatLon> CoverageMap::sample_point(Rng& rng, double min_clearance_m) const {
  const Layer& l = layers_[0];
  std::vector<cv::Point> cells;
  for (int y = 0; y < l.dist_m.rows; ++y) {
    const float* d = l.dist_m.ptr<float>(y);
    for (int x = 0; x < l.dist_m.cols; ++x)
      if (d[x] >= min_clearance_m) cells.emplace_back(x, y);
  }
  for (int attempt = 0; attempt < 50 && !cells.empty(); ++attempt) {
    const cv::Point c = cells[static_cast<size_t>(rng.uniform_int(0, static_cast<int>(cells.size()) - 1))];
    const cv::Point2d raster_px((c.x - 1 + rng.uniform()) * l.factor - 0.5, (c.y - 1 + rng.uniform()) * l.factor - 0.5);
    const geo::LatLon p = l.raster->latlon_at(raster_px);
    if (geo::is_valid(p) && clearance_m(p) >= min_clearance_m) return p;
  }
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
geo::LocalFrame flight_frame(const std::vector<Waypoint>& route, double ground_elevation_m) {
  if (route.empty()) throw SimError("empty route");
  return geo::LocalFrame({route[0].position.lat_deg, route[0].position.lon_deg, ground_elevation_m});
}

Trajectory fly_route(const std::vector<Waypoint>& route, const FlightSetup& setup) {
  const geo::LocalFrame frame = flight_frame(route, setup.ground_elevation_m);
  FlightParams params = setup.params;
  params.ground_down_m = 0.0;  // the frame's origin is on the ground
  return fly(to_plan(route, frame, setup.alt_agl_m), params, setup.duration_s, setup.imu_rate_hz);
}

FootprintCheck check_footprints(const Trajectory& trajectory, const geo::LocalFrame& frame, const FlightSetup& setup,
                                const CoverageMap& coverage, double margin_m) {
  const std::vector<Eigen::Vector2d> probes = footprint_probe_pixels(setup.camera, 6);
  FootprintCheck out;
  std::vector<geo::LatLon> pts;
  std::vector<double> clearance;
  for (size_t i = 0; i < setup.frame_times_s.size(); ++i) {
    const Pose pose = trajectory.at(setup.frame_times_s[i]);
    const CameraPose cam = camera_pose(setup.camera, pose.p_ned_m, pose.q_body_to_ned);
    pts.clear();
    bool blind = false;
    for (const Eigen::Vector2d& px : probes) {
      const auto g = ground_point(setup.camera, cam, px, 0.0);
      if (!g) {
        blind = true;
        break;
      }
      const geo::LatLonAlt lla = frame.from_ned(*g);
      pts.push_back({lla.lat_deg, lla.lon_deg});
    }
    double worst = 0.0;
    if (!blind) {
      coverage.clearance_m(pts, clearance);
      worst = *std::min_element(clearance.begin(), clearance.end());
    }
    ++out.frames_checked;
    out.min_clearance_m = std::min(out.min_clearance_m, worst);
    if (blind || worst < margin_m) {
      if (out.first_bad_frame < 0) out.first_bad_frame = static_cast<int>(i);
      ++out.frames_outside;
    }
  }
  return out;
}

double footprint_reach_m(const geo::CameraModel& camera, double height_m, double bank_rad, double pitch_rad) {
  const CameraPose cam = camera_pose(camera, Eigen::Vector3d(0, 0, -height_m),
                                     geo::quat_from_euler({bank_rad, pitch_rad, 0.0}));
  double reach = 0.0;
  for (const Eigen::Vector2d& px : footprint_probe_pixels(camera, 6)) {
    const auto g = ground_point(camera, cam, px, 0.0);
    if (!g) return 1e300;
    reach = std::max(reach, g->head<2>().norm());
  }
  return reach;
}

// ---------------------------------------------------------------------------------------------
namespace {

// One randomised construction of a route in the planning frame (origin = start, on the ground).
class RouteBuilder {
 public:
  RouteBuilder(const CoverageMap& coverage, const geo::LocalFrame& frame, Rng& rng, double need_leg_m,
               double need_turn_m, double orbit_radius_m, double orbit_need_m)
      : cov_(coverage), frame_(frame), rng_(rng), need_leg_(need_leg_m), need_turn_(need_turn_m),
        orbit_r_(orbit_radius_m), orbit_need_(orbit_need_m) {}

  // Fills `items` (NED) until the path is `length_m` long; false when it gets stuck.
  bool build(double length_m, bool want_orbit, std::vector<PlanItem>& items) {
    items.clear();
    items.push_back({Eigen::Vector2d::Zero(), 0.0, 0.0, 0.0});
    double heading = rng_.uniform(-kPi, kPi);
    double total = 0.0;
    // First leg straight out from the start.
    if (!add_leg(items, heading)) return false;
    total += (items.back().ne_m - items[items.size() - 2].ne_m).norm();
    // Then the turn repertoire: 90, 180, orbit, then a mix.
    const std::vector<int> pattern{90, 180, -1, 90, 0, 180, 0, 90, 0};
    for (size_t k = 0; total < length_m; ++k) {
      const int kind = pattern[std::min(k, pattern.size() - 1)];
      const Eigen::Vector2d here = items.back().ne_m;
      if (kind == -1) {
        if (want_orbit && length_m - total > 2.0 * kPi * orbit_r_ * 0.8 && add_orbit(items, heading)) {
          total += 2.0 * kPi * orbit_r_;
        }
        continue;
      }
      double turn_deg = kind;
      bool ok = false;
      for (int attempt = 0; attempt < 60 && !ok; ++attempt) {
        // Past 30 failed tries any sharp turn will do.
        const double base = (kind == 0 || attempt >= 30) ? rng_.uniform(40.0, 170.0) : turn_deg + rng_.uniform(-5.0, 5.0);
        const double sign = rng_.uniform() < 0.5 ? -1.0 : 1.0;
        const double new_heading = heading + sign * base * kDegToRad;
        if (add_leg(items, new_heading)) {
          heading = new_heading;
          ok = true;
        }
      }
      if (!ok) return false;
      total += (items.back().ne_m - here).norm();
    }
    return true;
  }

 private:
  double clearance(const Eigen::Vector2d& ne) {
    const geo::LatLonAlt lla = frame_.from_ned(Eigen::Vector3d(ne.x(), ne.y(), 0.0));
    return cov_.clearance_m({lla.lat_deg, lla.lon_deg});
  }

  bool leg_clear(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
    const double len = (b - a).norm();
    const int n = std::max(2, static_cast<int>(len / 25.0));
    std::vector<geo::LatLon> pts;
    for (int i = 0; i <= n; ++i) {
      const Eigen::Vector2d p = a + (b - a) * (static_cast<double>(i) / n);
      const geo::LatLonAlt lla = frame_.from_ned(Eigen::Vector3d(p.x(), p.y(), 0.0));
      pts.push_back({lla.lat_deg, lla.lon_deg});
    }
    std::vector<double> c;
    cov_.clearance_m(pts, c);
    return *std::min_element(c.begin(), c.end()) >= need_leg_;
  }

  bool add_leg(std::vector<PlanItem>& items, double heading) {
    const Eigen::Vector2d from = items.back().ne_m;
    for (int attempt = 0; attempt < 6; ++attempt) {
      const double len = rng_.uniform(300.0, 1000.0);
      const Eigen::Vector2d to = from + len * Eigen::Vector2d(std::cos(heading), std::sin(heading));
      if (clearance(to) >= need_turn_ && leg_clear(from, to)) {
        items.push_back({to, 0.0, 0.0, 0.0});
        return true;
      }
    }
    return false;
  }

  bool add_orbit(std::vector<PlanItem>& items, double heading) {
    const Eigen::Vector2d at = items.back().ne_m;
    for (int attempt = 0; attempt < 4; ++attempt) {
      const double side = rng_.uniform() < 0.5 ? -1.0 : 1.0;  // +1: centre to the right = clockwise
      const Eigen::Vector2d right(-std::sin(heading), std::cos(heading));
      const Eigen::Vector2d centre = at + side * orbit_r_ * right;
      if (clearance(centre) >= orbit_r_ + orbit_need_) {
        items.push_back({centre, 0.0, orbit_r_, side});
        // Leave the orbit toward a point ahead, like the waypoint it was flown from.
        items.push_back({at + Eigen::Vector2d(std::cos(heading), std::sin(heading)), 0.0, 0.0, 0.0});
        return true;
      }
    }
    return false;
  }

  const CoverageMap& cov_;
  const geo::LocalFrame& frame_;
  Rng& rng_;
  double need_leg_, need_turn_, orbit_r_, orbit_need_;
};

}  // namespace

PlannedRoute plan_automatic_route(const CoverageMap& coverage, const FlightSetup& setup, uint64_t seed, double margin_m) {
  const AircraftLimits& lim = setup.params.limits;
  const double h = setup.alt_agl_m;
  const double airspeed = std::clamp(setup.params.airspeed_command_mps, lim.min_airspeed_mps, lim.max_airspeed_mps);
  const double ground_speed_max = airspeed + setup.params.wind.mean_ned_mps().norm() + 1.5;
  const double reach_level = footprint_reach_m(setup.camera, h, 0.0, lim.trim_alpha_rad);
  // Cross-track wander and gust drift on a straight leg.
  const double need_leg = reach_level + margin_m + 25.0;
  if (coverage.max_clearance_m() < need_leg) {
    throw SimError("map too small for the camera footprint: at " + std::to_string(static_cast<int>(h)) +
                   " m above ground the footprint reaches " + std::to_string(static_cast<int>(reach_level)) +
                   " m from the aircraft, but no point of the map is more than " +
                   std::to_string(static_cast<int>(coverage.max_clearance_m())) +
                   " m from missing imagery; fly lower (--altitude), narrow the field of view or use a larger map");
  }
  const double length_needed = setup.duration_s * ground_speed_max * 1.1 + 200.0;
  Rng rng(seed);

  PlannedRoute out;
  const std::vector<double> banks_deg{35.0, 30.0, 25.0, 20.0, 15.0};
  for (double bank_deg : banks_deg) {
    const double bank = std::min(bank_deg * kDegToRad, lim.max_bank_rad);
    const double turn_radius = ground_speed_max * ground_speed_max / (kGravityMps2 * std::tan(bank));
    const double reach_bank = footprint_reach_m(setup.camera, h, bank, lim.trim_alpha_rad);
    const double orbit_r = std::max(180.0, 1.5 * turn_radius);
    const double orbit_bank = std::min(bank, std::atan(ground_speed_max * ground_speed_max / (kGravityMps2 * orbit_r)));
    const double orbit_need = footprint_reach_m(setup.camera, h, orbit_bank + 5.0 * kDegToRad, lim.trim_alpha_rad) + margin_m;
    for (double relax : {1.0, 0.6, 0.3, 0.0}) {
      const double need_turn = need_leg + relax * std::max(0.0, reach_bank + turn_radius + margin_m - need_leg);
      for (int attempt = 0; attempt < 6; ++attempt) {
        ++out.attempts;
        auto start = coverage.sample_point(rng, need_turn);
        if (!start) start = coverage.sample_point(rng, need_leg);
        if (!start) continue;
        const geo::LocalFrame frame({start->lat_deg, start->lon_deg, setup.ground_elevation_m});
        RouteBuilder builder(coverage, frame, rng, need_leg, need_turn, orbit_r, orbit_need);
        std::vector<PlanItem> items;
        if (!builder.build(length_needed, setup.duration_s > 100.0, items)) continue;
        std::vector<Waypoint> route;
        for (const PlanItem& it : items) {
          const geo::LatLonAlt lla = frame.from_ned(Eigen::Vector3d(it.ne_m.x(), it.ne_m.y(), 0.0));
          Waypoint wp;
          wp.position = {lla.lat_deg, lla.lon_deg};
          wp.orbit_radius_m = it.orbit_radius_m;
          wp.orbit_turns = it.orbit_turns;
          route.push_back(wp);
        }
        FlightSetup trial = setup;
        trial.params.guidance.max_bank_command_rad = bank;
        const Trajectory traj = fly_route(route, trial);
        const FootprintCheck check = check_footprints(traj, flight_frame(route, setup.ground_elevation_m), trial, coverage, margin_m);
        if (check.frames_outside == 0) {
          out.route = std::move(route);
          out.guidance = trial.params.guidance;
          return out;
        }
      }
    }
  }
  throw SimError("could not find an automatic route that keeps the camera footprint over valid imagery after " +
                 std::to_string(out.attempts) + " tries (footprint reach " + std::to_string(static_cast<int>(reach_level)) +
                 " m, best map clearance " + std::to_string(static_cast<int>(coverage.max_clearance_m())) +
                 " m); fly lower (--altitude), shorten the flight or give a route file (--route)");
}

}  // namespace orthonav::sim
