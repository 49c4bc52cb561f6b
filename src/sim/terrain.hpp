// The simulated world's ground surface and its misregistration against the map (issue #11 items 1
// and 2). Terrain: heights over the flight's local NED frame on a regular grid, resampled once from a
// DEM and/or a synthetic smooth relief, so the renderer can intersect every camera ray with it
// (relief displacement and scale change as a real camera sees them). Misregistration: a smooth
// displacement field plus a global offset between the world the camera sees and the map the
// estimator matches against (two surveys never agree exactly). Pure: no files after construction.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "geo/geo.hpp"

namespace orthonav::maps {
class Dem;
}

namespace orthonav::sim {

// A smooth random field: the sum of `components` plane waves with random directions, phases and
// wavelengths in [0.5, 2] x wavelength_m, scaled to the given RMS. Deterministic from the seed.
class SmoothField {
 public:
  SmoothField() = default;  // zero everywhere
  SmoothField(double rms, double wavelength_m, uint64_t seed, int components = 24);
  double at(double north_m, double east_m) const;
  double rms() const { return rms_; }

 private:
  struct Wave {
    double kn, ke, phase;
  };
  std::vector<Wave> waves_;
  double amplitude_ = 0.0, rms_ = 0.0;
};

// Heights of the ground as NED down values (m) on a grid over [n0, n0 + rows*spacing] x [e0, ...].
class Terrain {
 public:
  // Flat at down = ground_down_m everywhere (the simulator's world before terrain).
  static Terrain flat(double ground_down_m);
  // down(n, e) sampled on the grid (outside it: the nearest edge value).
  static Terrain sampled(double north0_m, double east0_m, double extent_north_m, double extent_east_m,
                         double spacing_m, const std::function<double(double, double)>& down_m);
  // The world of a flight: the DEM's heights (where it has none: ground_elevation_m) plus a smooth
  // relief of relief_rms_m, over the NED box given, in the frame whose origin sits at
  // ground_elevation_m. No DEM and no relief: flat.
  static Terrain from_world(const geo::LocalFrame& frame, double ground_elevation_m, const maps::Dem* dem,
                            const SmoothField& relief, double north0_m, double east0_m, double extent_north_m,
                            double extent_east_m, double spacing_m = 15.0);

  bool is_flat() const { return rows_ == 0; }
  double down_m(double north_m, double east_m) const;
  double min_down_m() const { return min_down_; }  // the highest ground
  double max_down_m() const { return max_down_; }  // the lowest ground
  // The first point where the ray origin + t * dir (t > 0) meets the ground; nullopt when it does
  // not (pointing up, or the origin is under the ground).
  std::optional<Eigen::Vector3d> intersect(const Eigen::Vector3d& origin_ned_m, const Eigen::Vector3d& dir_ned) const;

 private:
  double n0_ = 0.0, e0_ = 0.0, spacing_ = 1.0;
  int rows_ = 0, cols_ = 0;
  std::vector<float> down_;  // row-major, rows along north
  double min_down_ = 0.0, max_down_ = 0.0;
};

// Where the world shows the map's content: world point (n, e) looks like the map at (n, e) + d(n, e),
// d = global offset + smooth field per axis. The map is then misregistered by -d against the world
// (and against the truth, which stays the world's).
struct Misregistration {
  // A field of rms_m per axis (wavelengths 0.5-2x wavelength_m) plus a global offset of offset_m in
  // a direction drawn from the seed.
  static Misregistration draw(double rms_m, double wavelength_m, double offset_m, uint64_t seed);

  Eigen::Vector2d offset_ne_m = Eigen::Vector2d::Zero();
  SmoothField field_n, field_e;
  Eigen::Vector2d at(double north_m, double east_m) const {
    return offset_ne_m + Eigen::Vector2d(field_n.at(north_m, east_m), field_e.at(north_m, east_m));
  }
  bool none() const { return offset_ne_m.isZero() && field_n.rms() == 0.0 && field_e.rms() == 0.0; }
};

}  // namespace orthonav::sim
