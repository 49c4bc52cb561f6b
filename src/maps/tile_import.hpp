// Filling a tile store without a network: tiling a georeferenced orthophoto (GDAL) into web
// tiles, and building the coarser "matcher resolution" zooms from the finest one.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "maps/mbtiles.hpp"

namespace orthonav::maps {

// JPEG for full tiles; PNG with an alpha mask for tiles at a survey's edge.
std::vector<uint8_t> encode_tile(const cv::Mat& bgr, const cv::Mat& valid, int jpeg_quality = 90);

struct ImportOptions {
  int zoom = -1;          // -1: the finest zoom not finer than the raster's own resolution / 1.1
  int min_zoom = -1;      // overviews down to this zoom; -1: zoom - 4
  std::string capture_date = "unknown";  // ISO date of the survey, when the operator knows it
  // The survey's stated horizontal accuracy (CE90, m), stored as kAccuracyMetadataKey; none: the
  // raster's own kAccuracyGdalItem if it has one.
  std::optional<double> accuracy_ce90_m;
  std::function<void(size_t done, size_t total)> on_progress;
};

struct ImportReport {
  int zoom = 0;
  size_t tiles = 0, overview_tiles = 0;
  double gsd_m = 0.0;  // of `zoom` at the raster's centre
};

ImportReport import_raster(const std::string& raster_path, MbtilesStore& store, const ImportOptions& options = {});

// Each coarser zoom from the one above it by 2x2 averaging, down to min_zoom; returns tiles made.
size_t build_overviews(MbtilesStore& store, int from_zoom, int min_zoom, const std::string& source);

// Writes the standard MBTiles metadata (name, format, bounds, center, minzoom, maxzoom) from the
// store's content; attribution and description when given.
void write_standard_metadata(MbtilesStore& store, const std::string& name, const std::string& attribution,
                             const std::string& description);

// Stores the survey's stated accuracy (CE90, m) as kAccuracyMetadataKey; MapError unless 0 < ce90 < 1000.
void set_stated_accuracy(MbtilesStore& store, double ce90_m);

std::string utc_now_iso8601();

}  // namespace orthonav::maps
