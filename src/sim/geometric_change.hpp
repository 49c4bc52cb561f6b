// Geometric change of the world between the map's survey and the flight (issue #11): content that
// moves, appears or disappears, not only its tone — field boundaries moved, buildings built and
// demolished with their shadows, trees grown and cut, water standing where there was land. Applied
// to the camera's world raster (never the map), before the seasonal model recolours it.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "maps/geo_raster.hpp"

namespace orthonav::sim {

struct GeometricChangeParams {
  // 0 = none; 1 = what a few years bring to farmland and suburbs (judgment: densities below);
  // up to 3. Object counts scale with it, sizes do not.
  double strength = 1.0;
  uint64_t seed = 1;
  double gsd_m = 0.5;  // ground metres per pixel of the image
};

// What was changed, for tests and the flight's notes (raster pixels).
struct GeometricChangeReport {
  struct MovedParcel {
    std::vector<cv::Point2f> corners;  // rotated rectangle whose content moved
    cv::Point2f shift_px;              // new(p) = old(p - shift) inside it
  };
  std::vector<MovedParcel> moved;
  int buildings_added = 0, buildings_removed = 0, trees_added = 0, trees_cut = 0, floods = 0;
  double changed_fraction = 0.0;  // share of valid pixels whose colour changed
};

// Densities per km² at strength 1: 8 field parcels moved by 3-15 m, 20 buildings added (8-30 m,
// with shadows), 10 removed, 150 tree crowns grown (radius 2-6 m, with shadows, in rows), 80 cut,
// 0.5 floods (20-120 m). Objects smaller than a pixel are skipped. `valid` (CV_8UC1, may be empty)
// marks pixels with imagery; others stay as they are. Deterministic for a seed and image.
cv::Mat apply_geometric_change(const cv::Mat& bgr, const cv::Mat& valid, const GeometricChangeParams& params,
                               GeometricChangeReport* report = nullptr);

// The camera's world from the imagery: geometric change (strength 0..3), then the seasonal model
// (sim/appearance.hpp, 0..1.5) recolouring old and new content alike, each seeded from `seed`.
// Used by the simulator and the closed loop's rendered camera alike.
maps::GeoRaster changed_world(const maps::GeoRaster& imagery, double geometric_change, double season, uint64_t seed,
                              GeometricChangeReport* report = nullptr);

}  // namespace orthonav::sim
