// Downloads a corridor's tiles into a tile store with libcurl's multi interface: per-host
// connection and request-rate limits, retries with exponential back-off and jitter, 429/503
// Retry-After honoured, every tile validated before it is stored, a coarser zoom fetched where the
// preferred one has no imagery, and resume for free (stored tiles are skipped; each tile is one
// SQLite transaction, so a kill -9 leaves nothing half-written).
#pragma once

#include <atomic>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "maps/mbtiles.hpp"
#include "tilefetch/tile_source.hpp"

namespace orthonav::tilefetch {

struct FetchProgress {
  size_t total = 0, done = 0, stored = 0, failed = 0;
  double bytes = 0.0, elapsed_s = 0.0, tiles_per_s = 0.0, eta_s = 0.0;
};
// "[#####-----] 1234/5000 tiles  25.3 tiles/s  1.2 MB/s  ETA 2m31s" (bar) or a plain line.
std::string progress_line(const FetchProgress& p, bool bar);

struct FetchOptions {
  std::string key;
  std::string user_agent;       // empty: "orthonav/<version> (UAV imagery pre-fetch)"
  int fallback_zoom = 18;       // fetched where the preferred zoom has no imagery; -1: none
  int max_parallel = 8;
  double timeout_s = 30.0;      // whole request
  double stall_s = 10.0;        // no byte for this long: the request is dropped and retried
  int max_attempts = 6;
  double backoff_base_s = 0.5, backoff_max_s = 30.0;
  double max_retry_after_s = 120.0;
  int placeholder_threshold = 3;
  double max_gsd_m = 0.5;       // M2: coarser tiles are stored but flagged
  double stale_years = 2.0;     // M2: older captures are stored but flagged
  std::function<void(const FetchProgress&)> on_progress;
  double progress_interval_s = 0.5;
  const std::atomic<bool>* cancel = nullptr;
};

struct FetchReport {
  size_t planned = 0, already_present = 0, stored = 0, fallback_stored = 0, no_imagery = 0, failed = 0;
  size_t placeholders = 0, invalid_bodies = 0, retries = 0, rate_limited = 0;
  size_t flagged_coarse = 0, flagged_stale = 0, capture_date_unknown = 0;
  double bytes = 0.0, wall_s = 0.0;
  std::map<std::string, size_t> failure_reasons;
  bool cancelled = false;
};

// `tiles` at the preferred zoom. Throws FetchError when the source refuses us outright (a session
// cannot be made, or every request so far was 401/403: a wrong key).
FetchReport fetch_tiles(maps::MbtilesStore& store, const TileSource& source, const std::vector<geo::TileXY>& tiles,
                        const FetchOptions& options);

}  // namespace orthonav::tilefetch
