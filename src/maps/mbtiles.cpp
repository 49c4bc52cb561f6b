#include "maps/mbtiles.hpp"

#include <sqlite3.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>

namespace orthonav::maps {

namespace {

// MBTiles rows count from the south (TMS); XYZ rows from the north.
int tms_row(const geo::TileXY& t) { return (1 << t.zoom) - 1 - t.y; }

struct Stmt {
  sqlite3_stmt* s = nullptr;
  Stmt(sqlite3* db, const char* sql, const std::string& path) {
    if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) != SQLITE_OK)
      throw MapError("tile store '" + path + "': " + sqlite3_errmsg(db) + " (is it an MBTiles file?)");
  }
  ~Stmt() { sqlite3_finalize(s); }
  Stmt& bind(int i, int v) {
    sqlite3_bind_int(s, i, v);
    return *this;
  }
  Stmt& bind(int i, const std::string& v) {
    sqlite3_bind_text(s, i, v.c_str(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& bind_blob(int i, const std::vector<uint8_t>& v) {
    sqlite3_bind_blob(s, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  bool step() { return sqlite3_step(s) == SQLITE_ROW; }
  int step_done() { return sqlite3_step(s); }
  std::string text(int col) const {
    const auto* p = sqlite3_column_text(s, col);
    return p ? reinterpret_cast<const char*>(p) : "";
  }
};

const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS metadata (name TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS tiles (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, tile_data BLOB);
CREATE UNIQUE INDEX IF NOT EXISTS tile_index ON tiles (zoom_level, tile_column, tile_row);
CREATE TABLE IF NOT EXISTS tile_info (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, source TEXT,
  downloaded_utc TEXT, capture_date TEXT, validation TEXT, content_hash TEXT,
  PRIMARY KEY (zoom_level, tile_column, tile_row));
)sql";

}  // namespace

uint64_t fnv1a64(const std::vector<uint8_t>& bytes) {
  uint64_t h = 1469598103934665603ull;
  for (uint8_t b : bytes) h = (h ^ b) * 1099511628211ull;
  return h;
}

std::string hex64(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

MbtilesStore::MbtilesStore(const std::string& path, Mode mode) : path_(path) {
  const int flags = mode == Mode::kReadOnly ? SQLITE_OPEN_READONLY : (SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
  if (sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_FULLMUTEX, nullptr) != SQLITE_OK) {
    const std::string why = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw MapError("tile store '" + path + "': cannot open (" + why + ")" +
                   (mode == Mode::kReadOnly ? "; check the path" : "; check the folder exists and is writable"));
  }
  sqlite3_busy_timeout(db_, 5000);
  try {
    if (mode == Mode::kReadWrite) exec(kSchema);
    // Reading the schema here turns "not a database" into an error at open, not mid-flight.
    Stmt check(db_, "SELECT count(*) FROM tiles", path_);
    check.step();
  } catch (...) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
}

MbtilesStore::~MbtilesStore() {
  if (batch_) sqlite3_exec(db_, "COMMIT", nullptr, nullptr, nullptr);
  sqlite3_close(db_);
}

void MbtilesStore::exec(const std::string& sql) const {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string why = err ? err : "unknown error";
    sqlite3_free(err);
    throw MapError("tile store '" + path_ + "': " + why + " (is it an MBTiles file, and is the disk full?)");
  }
}

MbtilesStore::Batch::Batch(MbtilesStore& s) : store_(s) {
  std::lock_guard lock(store_.mutex_);
  store_.exec("BEGIN");
  store_.batch_ = true;
}
MbtilesStore::Batch::~Batch() {
  std::lock_guard lock(store_.mutex_);
  if (store_.batch_) sqlite3_exec(store_.db_, "COMMIT", nullptr, nullptr, nullptr);
  store_.batch_ = false;
}
void MbtilesStore::Batch::commit() {
  std::lock_guard lock(store_.mutex_);
  store_.exec("COMMIT");
  store_.exec("BEGIN");
}

void MbtilesStore::set_metadata(const std::string& name, const std::string& value) {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "INSERT OR REPLACE INTO metadata (name, value) VALUES (?, ?)", path_);
  s.bind(1, name).bind(2, value);
  if (s.step_done() != SQLITE_DONE) throw MapError("tile store '" + path_ + "': " + sqlite3_errmsg(db_));
}

std::optional<std::string> MbtilesStore::metadata(const std::string& name) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT value FROM metadata WHERE name = ?", path_);
  s.bind(1, name);
  if (!s.step()) return std::nullopt;
  return s.text(0);
}

std::map<std::string, std::string> MbtilesStore::all_metadata() const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT name, value FROM metadata ORDER BY name", path_);
  std::map<std::string, std::string> out;
  while (s.step()) out[s.text(0)] = s.text(1);
  return out;
}

void MbtilesStore::put_tile(const geo::TileXY& t, const std::vector<uint8_t>& bytes, const TileProvenance& info) {
  std::lock_guard lock(mutex_);
  const bool own = !batch_;
  if (own) exec("BEGIN");
  try {
    Stmt s(db_, "INSERT OR REPLACE INTO tiles (zoom_level, tile_column, tile_row, tile_data) VALUES (?, ?, ?, ?)", path_);
    s.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t)).bind_blob(4, bytes);
    if (s.step_done() != SQLITE_DONE) throw MapError("tile store '" + path_ + "': " + sqlite3_errmsg(db_) + " (disk full?)");
    TileProvenance with_hash = info;
    if (with_hash.content_hash.empty()) with_hash.content_hash = hex64(fnv1a64(bytes));
    write_info(t, with_hash);
  } catch (...) {
    if (own) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  if (own) exec("COMMIT");
}

void MbtilesStore::record_miss(const geo::TileXY& t, const TileProvenance& info) {
  std::lock_guard lock(mutex_);
  Stmt d(db_, "DELETE FROM tiles WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?", path_);
  d.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
  d.step_done();
  write_info(t, info);
}

void MbtilesStore::write_info(const geo::TileXY& t, const TileProvenance& info) {
  Stmt p(db_,
         "INSERT OR REPLACE INTO tile_info (zoom_level, tile_column, tile_row, source, downloaded_utc, capture_date, "
         "validation, content_hash) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
         path_);
  p.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t)).bind(4, info.source).bind(5, info.downloaded_utc);
  p.bind(6, info.capture_date.empty() ? std::string("unknown") : info.capture_date).bind(7, info.validation);
  p.bind(8, info.content_hash);
  if (p.step_done() != SQLITE_DONE) throw MapError("tile store '" + path_ + "': " + sqlite3_errmsg(db_) + " (disk full?)");
}

void MbtilesStore::remove_tile(const geo::TileXY& t) {
  std::lock_guard lock(mutex_);
  for (const char* sql : {"DELETE FROM tiles WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?",
                          "DELETE FROM tile_info WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?"}) {
    Stmt d(db_, sql, path_);
    d.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
    d.step_done();
  }
}

bool MbtilesStore::is_known(const geo::TileXY& t) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT 1 FROM tile_info WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?", path_);
  s.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
  if (s.step()) return true;
  Stmt s2(db_, "SELECT 1 FROM tiles WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?", path_);
  s2.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
  return s2.step();
}

std::vector<geo::TileXY> MbtilesStore::tiles_with_hash(const std::string& content_hash) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_,
         "SELECT i.zoom_level, i.tile_column, i.tile_row FROM tile_info i JOIN tiles t ON t.zoom_level = i.zoom_level AND "
         "t.tile_column = i.tile_column AND t.tile_row = i.tile_row WHERE i.content_hash = ?",
         path_);
  s.bind(1, content_hash);
  std::vector<geo::TileXY> out;
  while (s.step()) {
    const int z = sqlite3_column_int(s.s, 0);
    out.push_back({sqlite3_column_int(s.s, 1), (1 << z) - 1 - sqlite3_column_int(s.s, 2), z});
  }
  return out;
}

std::vector<std::string> MbtilesStore::placeholder_hashes() const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT DISTINCT content_hash FROM tile_info WHERE validation LIKE 'placeholder%'", path_);
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.text(0));
  return out;
}

bool MbtilesStore::has_tile(const geo::TileXY& t) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT 1 FROM tiles WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?", path_);
  s.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
  return s.step();
}

std::optional<std::vector<uint8_t>> MbtilesStore::tile(const geo::TileXY& t) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT tile_data FROM tiles WHERE zoom_level = ? AND tile_column = ? AND tile_row = ?", path_);
  s.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
  if (!s.step()) return std::nullopt;
  const auto* p = static_cast<const uint8_t*>(sqlite3_column_blob(s.s, 0));
  const int n = sqlite3_column_bytes(s.s, 0);
  return std::vector<uint8_t>(p, p + n);
}

std::optional<TileProvenance> MbtilesStore::provenance(const geo::TileXY& t) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_,
         "SELECT source, downloaded_utc, capture_date, validation, content_hash FROM tile_info WHERE zoom_level = ? AND "
         "tile_column = ? AND tile_row = ?",
         path_);
  s.bind(1, t.zoom).bind(2, t.x).bind(3, tms_row(t));
  if (!s.step()) return std::nullopt;
  return TileProvenance{s.text(0), s.text(1), s.text(2), s.text(3), s.text(4)};
}

std::vector<geo::TileXY> MbtilesStore::tiles(int zoom) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT tile_column, tile_row FROM tiles WHERE zoom_level = ? ORDER BY tile_row, tile_column", path_);
  s.bind(1, zoom);
  std::vector<geo::TileXY> out;
  while (s.step()) {
    const int x = sqlite3_column_int(s.s, 0), row = sqlite3_column_int(s.s, 1);
    out.push_back({x, (1 << zoom) - 1 - row, zoom});
  }
  return out;
}

std::vector<int> MbtilesStore::zooms() const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT DISTINCT zoom_level FROM tiles ORDER BY zoom_level DESC", path_);
  std::vector<int> out;
  while (s.step()) out.push_back(sqlite3_column_int(s.s, 0));
  return out;
}

size_t MbtilesStore::integer_at_zoom(const char* sql, int zoom) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, sql, path_);
  s.bind(1, zoom);
  return s.step() ? static_cast<size_t>(sqlite3_column_int64(s.s, 0)) : 0;
}

size_t MbtilesStore::tile_count(int zoom) const { return integer_at_zoom("SELECT count(*) FROM tiles WHERE zoom_level = ?", zoom); }

std::optional<cv::Rect> MbtilesStore::tile_range(int zoom) const {
  std::lock_guard lock(mutex_);
  Stmt s(db_, "SELECT min(tile_column), max(tile_column), min(tile_row), max(tile_row), count(*) FROM tiles WHERE zoom_level = ?",
         path_);
  s.bind(1, zoom);
  if (!s.step() || sqlite3_column_int64(s.s, 4) == 0) return std::nullopt;
  const int x0 = sqlite3_column_int(s.s, 0), x1 = sqlite3_column_int(s.s, 1);
  const int row0 = sqlite3_column_int(s.s, 2), row1 = sqlite3_column_int(s.s, 3);
  const int n = (1 << zoom) - 1;
  return cv::Rect(x0, n - row1, x1 - x0 + 1, row1 - row0 + 1);
}

std::map<std::string, size_t> MbtilesStore::count_by(const std::string& column) const {
  if (column != "source" && column != "capture_date" && column != "validation")
    throw MapError("tile store: cannot group by '" + column + "'");
  std::lock_guard lock(mutex_);
  // Only stored tiles: recorded misses are holes, not imagery.
  Stmt s(db_,
         ("SELECT i." + column + ", count(*) FROM tile_info i JOIN tiles t ON t.zoom_level = i.zoom_level AND "
          "t.tile_column = i.tile_column AND t.tile_row = i.tile_row GROUP BY i." + column).c_str(),
         path_);
  std::map<std::string, size_t> out;
  while (s.step()) out[s.text(0)] = static_cast<size_t>(sqlite3_column_int64(s.s, 1));
  return out;
}

size_t MbtilesStore::tile_bytes(int zoom) const {
  return integer_at_zoom("SELECT sum(length(tile_data)) FROM tiles WHERE zoom_level = ?", zoom);
}

void MbtilesStore::set_corridor(const StoredCorridor& c) {
  nlohmann::json j;
  j["buffer_m"] = c.buffer_m;
  j["zooms"] = c.zooms;
  for (const auto& p : c.polyline) j["polyline"].push_back({p.lat_deg, p.lon_deg});
  set_metadata("orthonav:corridor", j.dump());
}

std::optional<StoredCorridor> MbtilesStore::corridor() const {
  const auto v = metadata("orthonav:corridor");
  if (!v) return std::nullopt;
  try {
    const auto j = nlohmann::json::parse(*v);
    StoredCorridor c;
    c.buffer_m = j.at("buffer_m").get<double>();
    c.zooms = j.value("zooms", std::vector<int>{});
    for (const auto& p : j.at("polyline")) c.polyline.push_back({p.at(0).get<double>(), p.at(1).get<double>()});
    return c;
  } catch (const nlohmann::json::exception& e) {
    throw MapError("tile store '" + path_ + "': metadata orthonav:corridor is not valid (" + e.what() +
                   "); re-plan the store with `orthonav maps fetch`");
  }
}

// ---------------------------------------------------------------------------------------------

WebMercatorGrid::WebMercatorGrid(std::vector<int> zooms, std::vector<cv::Rect> tile_ranges, double centre_lat_deg)
    : zooms_(std::move(zooms)), ranges_(std::move(tile_ranges)), centre_lat_deg_(centre_lat_deg) {}

double WebMercatorGrid::level_gsd_m(int level) const { return geo::ground_resolution_mpp(centre_lat_deg_, zoom_of(level)); }

cv::Rect WebMercatorGrid::level_extent_px(int level) const {
  const cv::Rect& r = ranges_.at(static_cast<size_t>(level));
  const int n = geo::kTileSizePx;
  return {r.x * n, r.y * n, r.width * n, r.height * n};
}

GeoBounds WebMercatorGrid::bounds() const {
  if (ranges_.empty()) return {};
  const cv::Rect& r = ranges_[0];
  const int z = zooms_[0];
  const geo::LatLon nw = geo::tile_nw_corner(r.x, r.y, z), se = geo::tile_nw_corner(r.x + r.width, r.y + r.height, z);
  return {se.lat_deg, nw.lat_deg, nw.lon_deg, se.lon_deg};
}

void WebMercatorGrid::to_pixels(int level, const std::vector<geo::LatLon>& points, std::vector<cv::Point2d>& out) const {
  const int z = zoom_of(level);
  out.resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    if (!geo::is_valid(points[i]) || std::abs(points[i].lat_deg) > geo::kWebMercatorMaxLatDeg) {
      out[i] = {std::nan(""), std::nan("")};
      continue;
    }
    double px, py;
    geo::latlon_to_global_px(points[i], z, px, py);
    out[i] = {px - 0.5, py - 0.5};  // global pixel space is corner-based
  }
}

namespace {

class MbtilesProvider final : public WebMercatorGrid {
 public:
  MbtilesProvider(std::unique_ptr<MbtilesStore> store, std::vector<int> zooms, std::vector<cv::Rect> ranges, double lat)
      : WebMercatorGrid(std::move(zooms), std::move(ranges), lat), store_(std::move(store)) {
    if (const auto text = store_->metadata(kAccuracyMetadataKey))
      accuracy_ce90_m_ = parse_accuracy_ce90_m(*text, "tile store '" + store_->path() + "' (metadata " + kAccuracyMetadataKey + ")");
  }
  std::string description() const override { return store_->path(); }
  std::optional<double> stated_accuracy_ce90_m() const override { return accuracy_ce90_m_; }
  std::optional<RawTile> read(const TileKey& key) const override {
    if (key.level < 0 || key.level >= level_count()) return std::nullopt;
    const int z = zoom_of(key.level);
    if (key.x < 0 || key.y < 0 || key.x >= (1 << z) || key.y >= (1 << z)) return std::nullopt;
    auto bytes = store_->tile({key.x, key.y, z});
    if (!bytes) return std::nullopt;
    RawTile t;
    t.encoded = std::move(*bytes);
    return t;
  }

 private:
  std::unique_ptr<MbtilesStore> store_;
  std::optional<double> accuracy_ce90_m_;
};

}  // namespace

std::shared_ptr<const TileProvider> open_mbtiles_tiles(const std::string& path) {
  auto store = std::make_unique<MbtilesStore>(path, MbtilesStore::Mode::kReadOnly);
  std::vector<int> zooms = store->zooms();
  if (zooms.empty()) throw MapError("tile store '" + path + "' has no tiles; fetch or import imagery into it first");
  std::vector<cv::Rect> ranges;
  for (int z : zooms) ranges.push_back(*store->tile_range(z));
  const cv::Rect& r = ranges[0];
  const double lat = geo::global_px_to_latlon(0, (r.y + r.height / 2.0) * geo::kTileSizePx, zooms[0]).lat_deg;
  return std::make_shared<MbtilesProvider>(std::move(store), std::move(zooms), std::move(ranges), lat);
}

}  // namespace orthonav::maps
