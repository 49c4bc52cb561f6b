// The mission imagery store: one MBTiles 1.3 file (SQLite) that copies to the aircraft as is.
// Standard `metadata` and `tiles` tables (TMS rows), plus `tile_info` with each tile's source,
// download time, capture date and validation result, and the planned corridor in the metadata.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "geo/web_mercator.hpp"
#include "maps/tiled_map.hpp"

struct sqlite3;

namespace orthonav::maps {

struct TileProvenance {
  std::string source;          // URL template or imported file
  std::string downloaded_utc;  // ISO 8601
  std::string capture_date;    // ISO date from the provider, or "unknown"
  std::string validation;      // "ok" or the reason it was kept despite a finding
  std::string content_hash;    // 64-bit FNV-1a of the bytes, hex (detects repeated placeholders)
};

// The corridor a store was planned for: its polyline and buffer, so verify and the runtime
// preload need no plan file.
struct StoredCorridor {
  std::vector<geo::LatLon> polyline;
  double buffer_m = 0.0;
  std::vector<int> zooms;
};

class MbtilesStore {
 public:
  enum class Mode { kReadOnly, kReadWrite };
  // Creates the schema when opening read-write. Throws MapError naming the file and the fix.
  MbtilesStore(const std::string& path, Mode mode);
  ~MbtilesStore();
  MbtilesStore(const MbtilesStore&) = delete;
  MbtilesStore& operator=(const MbtilesStore&) = delete;

  const std::string& path() const { return path_; }

  void set_metadata(const std::string& name, const std::string& value);
  std::optional<std::string> metadata(const std::string& name) const;
  std::map<std::string, std::string> all_metadata() const;

  // One transaction per call: after a crash the tile is either fully there or absent.
  void put_tile(const geo::TileXY& t, const std::vector<uint8_t>& bytes, const TileProvenance& info);
  // Groups many put_tile calls into one transaction (much faster); commits on destruction.
  class Batch {
   public:
    explicit Batch(MbtilesStore& s);
    ~Batch();
    void commit();  // commits what is written so far and begins a new transaction
   private:
    MbtilesStore& store_;
  };

  // A tile the source has no usable imagery for (404, blank, placeholder): kept in tile_info
  // without a tile, so a resumed download does not ask again and verify can name the hole.
  void record_miss(const geo::TileXY& t, const TileProvenance& info);
  void remove_tile(const geo::TileXY& t);
  // Stored or recorded as a miss.
  bool is_known(const geo::TileXY& t) const;
  std::vector<geo::TileXY> tiles_with_hash(const std::string& content_hash) const;
  // Content hashes recorded as placeholders.
  std::vector<std::string> placeholder_hashes() const;

  bool has_tile(const geo::TileXY& t) const;
  std::optional<std::vector<uint8_t>> tile(const geo::TileXY& t) const;
  std::optional<TileProvenance> provenance(const geo::TileXY& t) const;
  std::vector<geo::TileXY> tiles(int zoom) const;
  std::vector<int> zooms() const;  // finest first
  size_t tile_count(int zoom) const;
  // Tile index range at a zoom (XYZ rows): {min_x, min_y, max_x, max_y}; nullopt if empty.
  std::optional<cv::Rect> tile_range(int zoom) const;

  // Tile counts grouped by a tile_info column: "source", "capture_date" or "validation".
  std::map<std::string, size_t> count_by(const std::string& column) const;
  // Total bytes of tile data at a zoom.
  size_t tile_bytes(int zoom) const;

  void set_corridor(const StoredCorridor& c);
  std::optional<StoredCorridor> corridor() const;

 private:
  void exec(const std::string& sql) const;
  void write_info(const geo::TileXY& t, const TileProvenance& info);  // caller holds mutex_
  size_t integer_at_zoom(const char* sql, int zoom) const;
  std::string path_;
  sqlite3* db_ = nullptr;
  bool batch_ = false;
  mutable std::mutex mutex_;
};

uint64_t fnv1a64(const std::vector<uint8_t>& bytes);
std::string hex64(uint64_t v);

// Web-mercator levels as a TileProvider grid (finest zoom = level 0). Reading returns nothing:
// the base of the store's provider, and the grid the corridor planner counts tiles on.
class WebMercatorGrid : public TileProvider {
 public:
  // zooms finest first; ranges: tile index rectangle per zoom (same order); centre_lat for gsd.
  WebMercatorGrid(std::vector<int> zooms, std::vector<cv::Rect> tile_ranges, double centre_lat_deg);
  std::string description() const override { return "web-mercator grid"; }
  GeoBounds bounds() const override;
  int level_count() const override { return static_cast<int>(zooms_.size()); }
  int tile_px() const override { return geo::kTileSizePx; }
  double level_gsd_m(int level) const override;
  cv::Rect level_extent_px(int level) const override;
  void to_pixels(int level, const std::vector<geo::LatLon>& points, std::vector<cv::Point2d>& out) const override;
  std::optional<RawTile> read(const TileKey&) const override { return std::nullopt; }
  int zoom_of(int level) const { return zooms_.at(static_cast<size_t>(level)); }

 protected:
  std::vector<int> zooms_;
  std::vector<cv::Rect> ranges_;
  double centre_lat_deg_ = 0.0;
};

// The store's tiles as a pyramid for TiledMap (one read-only connection, thread-safe).
std::shared_ptr<const TileProvider> open_mbtiles_tiles(const std::string& path);

}  // namespace orthonav::maps
