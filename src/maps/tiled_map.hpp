// A map read tile by tile with bounded memory: a TileProvider (an MBTiles store or any GDAL raster)
// supplies 256 px tiles of a pyramid; TiledMap keeps the flight corridor preloaded in RAM, decodes
// tiles lazily into an LRU with a byte budget, and cuts MapSource windows from whatever level
// matches the requested resolution. Counts every disk read, so "no I/O in flight" is measurable.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <unordered_map>
#include <vector>

#include "maps/map_source.hpp"

namespace orthonav::maps {

// One tile as it comes from storage: encoded bytes (JPEG/PNG, decoded on use) or pixels.
struct RawTile {
  std::vector<uint8_t> encoded;
  cv::Mat bgr;    // CV_8UC3 when `encoded` is empty
  cv::Mat valid;  // CV_8UC1 (255 = imagery); empty = all valid
  size_t bytes() const { return encoded.size() + bgr.total() * bgr.elemSize() + valid.total(); }
};

struct TileKey {
  int level = 0, x = 0, y = 0;
  bool operator==(const TileKey&) const = default;
  auto operator<=>(const TileKey&) const = default;
};
struct TileKeyHash {
  size_t operator()(const TileKey& k) const {
    return (static_cast<size_t>(k.level) << 58) ^ (static_cast<size_t>(k.x) << 29) ^ static_cast<size_t>(k.y);
  }
};

// A pyramid of square tiles. Level 0 is the finest; each level's pixel grid has its own
// lat/lon <-> pixel mapping (OpenCV convention, pixel centres at integers). Implementations are
// thread-safe.
class TileProvider {
 public:
  virtual ~TileProvider() = default;
  virtual std::string description() const = 0;
  virtual GeoBounds bounds() const = 0;
  virtual int level_count() const = 0;
  virtual int tile_px() const = 0;
  // Ground metres per pixel of a level at the map's centre.
  virtual double level_gsd_m(int level) const = 0;
  // Pixel extent of a level (tiles cover it from its top-left corner in tile_px steps).
  virtual cv::Rect level_extent_px(int level) const = 0;
  // Pixel coordinates of lat/lon points at a level; NaN where the point has none.
  virtual void to_pixels(int level, const std::vector<geo::LatLon>& points, std::vector<cv::Point2d>& out) const = 0;
  // Reads one tile (disk I/O); nullopt where the store has none. Throws MapError on a read error.
  virtual std::optional<RawTile> read(const TileKey& key) const = 0;
  // As MapSource::stated_accuracy_ce90_m: from the store's or the raster's metadata.
  virtual std::optional<double> stated_accuracy_ce90_m() const { return std::nullopt; }
};

// The matcher's fine window is about the frame footprint / 400 (cpu_matcher): 1 m/px covers
// flights from ~350 m above ground with the 960 px, 60 deg camera. Lower it for lower flights.
inline constexpr double kDefaultPreloadFinestGsdM = 1.0;

struct TiledMapOptions {
  // Bytes of decoded tiles kept beyond the preloaded corridor.
  size_t cache_budget_bytes = size_t{256} << 20;
};

struct TiledMapStats {
  uint64_t disk_reads = 0;      // provider reads (cache misses that went to storage)
  uint64_t disk_reads_after_preload = 0;  // once a corridor is preloaded: reads it did not cover
  uint64_t decodes = 0;         // encoded tiles decoded
  uint64_t hits = 0;            // decoded tiles served from the LRU
  uint64_t evictions = 0;
  uint64_t decode_errors = 0;   // tiles that failed to decode (served as no imagery)
  size_t preloaded_tiles = 0, preloaded_bytes = 0;
  size_t cached_tiles = 0, cached_bytes = 0;
};

class TiledMap final : public MapSource {
 public:
  TiledMap(std::shared_ptr<const TileProvider> provider, TiledMapOptions options = {});

  // Reads every tile within `buffer_m` of the polyline into RAM (kept, never evicted) at every
  // level a window of finest_gsd_m or coarser is cut from; returns the number of tiles read. The
  // originals finer than that stay on disk (read lazily, counted): at z18 a 50 km corridor is
  // ~0.5 GB even as JPEG. A map that does not reach the corridor is fine.
  size_t preload_corridor(const std::vector<geo::LatLon>& polyline, double buffer_m,
                          double finest_gsd_m = kDefaultPreloadFinestGsdM);
  TiledMapStats stats() const;
  const TileProvider& provider() const { return *provider_; }

  std::string description() const override;
  GeoBounds bounds() const override { return provider_->bounds(); }
  double native_gsd_m() const override { return provider_->level_gsd_m(0); }
  bool has_imagery_at(const geo::LatLon& p) const override;
  MapWindow window(const WindowRequest& request) const override;
  std::optional<double> stated_accuracy_ce90_m() const override { return provider_->stated_accuracy_ce90_m(); }
  // Resamples the map onto any grid whose pixels map smoothly to lat/lon (e.g. a web-mercator
  // tile), at about gsd_m ground metres per pixel.
  void sample(cv::Size size, const std::function<geo::LatLon(double u, double v)>& pixel_to_latlon, double gsd_m,
              cv::Mat& bgr, cv::Mat& valid) const;

 private:
  struct Decoded {
    cv::Mat bgr, valid;  // empty bgr = no imagery
    size_t bytes() const { return bgr.total() * bgr.elemSize() + valid.total(); }
  };
  using DecodedPtr = std::shared_ptr<const Decoded>;

  DecodedPtr tile(const TileKey& key) const;
  DecodedPtr decode(const RawTile& raw, const TileKey& key) const;
  DecodedPtr from_parent(const TileKey& key) const;
  int level_for(double gsd_m) const;
  // Pixels of a level's rectangle, assembled from tiles (zeros where none).
  std::pair<cv::Mat, cv::Mat> mosaic(int level, const cv::Rect& r) const;

  std::shared_ptr<const TileProvider> provider_;
  TiledMapOptions options_;

  mutable std::mutex mutex_;
  // Preloaded corridor: raw tiles (null = known to be absent).
  std::unordered_map<TileKey, std::shared_ptr<const RawTile>, TileKeyHash> preloaded_;
  size_t preloaded_bytes_ = 0;
  bool corridor_set_ = false;
  // Decoded LRU, most recent first.
  mutable std::list<std::pair<TileKey, DecodedPtr>> lru_;
  mutable std::unordered_map<TileKey, std::list<std::pair<TileKey, DecodedPtr>>::iterator, TileKeyHash> lru_index_;
  mutable size_t cached_bytes_ = 0;
  mutable TiledMapStats counters_;
};

// Tiles of `level` within `buffer_m` of a polyline (each tile's centre within buffer + half its
// diagonal of a segment).
std::vector<TileKey> tiles_near_polyline(const TileProvider& provider, int level, const std::vector<geo::LatLon>& polyline,
                                         double buffer_m);

// Opens a map for the matcher: an MBTiles store (`.mbtiles`) or any GDAL raster, both tiled with
// bounded memory. Throws MapError with the path and what to fix.
std::shared_ptr<TiledMap> open_tiled_map(const std::string& path, const TiledMapOptions& options = {});

// Any GDAL raster as a pyramid of 256 px blocks (maps/gdal_tiles.cpp); the MBTiles store's is in
// maps/mbtiles.hpp.
std::shared_ptr<const TileProvider> open_gdal_tiles(const std::string& path, const std::string& crs_if_missing = "");

}  // namespace orthonav::maps
