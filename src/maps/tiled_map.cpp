#include "maps/tiled_map.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "maps/mbtiles.hpp"
#include "maps/tile_check.hpp"
#include "maps/window_cut.hpp"

namespace orthonav::maps {

namespace {
// Tile index of a pixel coordinate, also left of / above the grid's origin.
int tile_index(double px, int tile_px) { return static_cast<int>(std::floor(px / tile_px)); }
}  // namespace

TiledMap::TiledMap(std::shared_ptr<const TileProvider> provider, TiledMapOptions options)
    : provider_(std::move(provider)), options_(options) {
  if (!provider_ || provider_->level_count() < 1) throw MapError("tiled map: the store has no tiles");
}

std::string TiledMap::description() const {
  return provider_->description() + " (" + std::to_string(provider_->level_count()) + " levels, " +
         std::to_string(native_gsd_m()).substr(0, 5) + " m/px)";
}

int TiledMap::level_for(double gsd_m) const {
  // The coarsest level still at least as fine as the request: the window then only ever
  // downsamples, by less than 2x, from the level it is cut from.
  int best = 0;
  for (int l = 1; l < provider_->level_count(); ++l)
    if (provider_->level_gsd_m(l) <= gsd_m * (1.0 + 1e-9)) best = l;
  return best;
}

TiledMap::DecodedPtr TiledMap::decode(const RawTile& raw, const TileKey& key) const {
  auto d = std::make_shared<Decoded>();
  if (raw.encoded.empty()) {
    d->bgr = raw.bgr;
    d->valid = raw.valid.empty() ? cv::Mat(raw.bgr.size(), CV_8UC1, cv::Scalar(255)) : raw.valid;
    return d;
  }
  const int n = provider_->tile_px();
  auto img = decode_tile(raw.encoded, n);
  std::lock_guard lock(mutex_);
  ++counters_.decodes;
  if (!img) {
    if (counters_.decode_errors++ % 1000 < 5)
      spdlog::warn("map tile {}/{}/{} does not decode to a {} px 8-bit image: served as no imagery ({} so far; `orthonav maps "
                   "verify` lists them)",
                   key.level, key.x, key.y, n, counters_.decode_errors);
    return d;
  }
  d->bgr = std::move(img->bgr);
  d->valid = std::move(img->valid);
  return d;
}

TiledMap::DecodedPtr TiledMap::tile(const TileKey& key) const {
  std::shared_ptr<const RawTile> pre;
  bool in_corridor = false;
  {
    std::lock_guard lock(mutex_);
    if (auto it = lru_index_.find(key); it != lru_index_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second);
      ++counters_.hits;
      return it->second->second;
    }
    if (auto it = preloaded_.find(key); it != preloaded_.end()) {
      in_corridor = true;
      pre = it->second;
      if (!pre) return nullptr;  // known: no tile there
    }
  }
  std::optional<RawTile> read;
  if (!pre) {
    try {
      read = provider_->read(key);
    } catch (const MapError& e) {
      spdlog::warn("{}", e.what());
    }
    std::lock_guard lock(mutex_);
    ++counters_.disk_reads;
    if (corridor_set_ && !in_corridor) {
      if (counters_.disk_reads_after_preload++ % 100 == 0)
        spdlog::info("map: tile {}/{}/{} read from disk in flight: outside the preloaded corridor or finer than its finest "
                     "preloaded level ({} so far)",
                     key.level, key.x, key.y,
                     counters_.disk_reads_after_preload);
    }
  }
  DecodedPtr d;
  if (pre) d = decode(*pre, key);
  else if (read) d = decode(*read, key);
  else d = std::make_shared<Decoded>();  // absent: cached as such, so it is not looked up again
  if (d->bgr.empty()) d = from_parent(key);

  std::lock_guard lock(mutex_);
  if (auto it = lru_index_.find(key); it != lru_index_.end()) return it->second->second;  // raced
  lru_.emplace_front(key, d);
  lru_index_[key] = lru_.begin();
  cached_bytes_ += d->bytes() + 64;
  while (cached_bytes_ > options_.cache_budget_bytes && lru_.size() > 1) {
    cached_bytes_ -= lru_.back().second->bytes() + 64;
    lru_index_.erase(lru_.back().first);
    lru_.pop_back();
    ++counters_.evictions;
  }
  return d;
}

TiledMap::DecodedPtr TiledMap::from_parent(const TileKey& key) const {
  // Where the finest zoom has no imagery (a 404 or a placeholder, fetched at the zoom below as a
  // fallback), the quadrant of the parent tile stands in, upsampled.
  const int parent_level = key.level + 1;
  auto none = std::make_shared<Decoded>();
  if (parent_level >= provider_->level_count()) return none;
  const double ratio = provider_->level_gsd_m(parent_level) / provider_->level_gsd_m(key.level);
  if (std::abs(ratio - 2.0) > 0.01) return none;
  const DecodedPtr parent = tile({parent_level, key.x >> 1, key.y >> 1});
  if (!parent || parent->bgr.empty()) return none;
  const int n = provider_->tile_px(), h = n / 2;
  const cv::Rect q((key.x & 1) * h, (key.y & 1) * h, h, h);
  if (cv::countNonZero(parent->valid(q)) == 0) return none;
  auto d = std::make_shared<Decoded>();
  cv::resize(parent->bgr(q), d->bgr, cv::Size(n, n), 0, 0, cv::INTER_LINEAR);
  cv::resize(parent->valid(q), d->valid, cv::Size(n, n), 0, 0, cv::INTER_NEAREST);
  return d;
}

bool TiledMap::has_imagery_at(const geo::LatLon& p) const {
  std::vector<cv::Point2d> px;
  provider_->to_pixels(0, {p}, px);
  if (!std::isfinite(px[0].x) || !std::isfinite(px[0].y)) return false;
  const cv::Point c(static_cast<int>(std::lround(px[0].x)), static_cast<int>(std::lround(px[0].y)));
  if (!provider_->level_extent_px(0).contains(c)) return false;
  const int n = provider_->tile_px();
  const TileKey key{0, tile_index(c.x, n), tile_index(c.y, n)};
  const DecodedPtr t = tile(key);
  if (!t || t->bgr.empty()) return false;
  return t->valid.at<uint8_t>(c.y - key.y * n, c.x - key.x * n) != 0;
}

std::pair<cv::Mat, cv::Mat> TiledMap::mosaic(int level, const cv::Rect& r) const {
  const int n = provider_->tile_px();
  std::pair<cv::Mat, cv::Mat> s{cv::Mat::zeros(r.size(), CV_8UC3), cv::Mat::zeros(r.size(), CV_8UC1)};
  for (int ty = tile_index(r.y, n); ty * n < r.y + r.height; ++ty)
    for (int tx = tile_index(r.x, n); tx * n < r.x + r.width; ++tx) {
      const DecodedPtr t = tile({level, tx, ty});
      if (!t || t->bgr.empty()) continue;
      const cv::Rect tile_rect(tx * n, ty * n, n, n);
      const cv::Rect overlap = tile_rect & r;
      if (overlap.area() <= 0) continue;
      t->bgr(overlap - tile_rect.tl()).copyTo(s.first(overlap - r.tl()));
      t->valid(overlap - tile_rect.tl()).copyTo(s.second(overlap - r.tl()));
    }
  return s;
}

MapWindow TiledMap::window(const WindowRequest& request) const {
  const int level = level_for(request.gsd_m);
  return detail::cut_window(
      request, provider_->level_gsd_m(level), provider_->level_extent_px(level),
      [&](const std::vector<geo::LatLon>& p, std::vector<cv::Point2d>& out) { provider_->to_pixels(level, p, out); },
      [&](const cv::Rect& r) {
        auto [bgr, valid] = mosaic(level, r);
        return detail::SourcePixels{bgr, valid};
      });
}

void TiledMap::sample(cv::Size size, const std::function<geo::LatLon(double, double)>& pixel_to_latlon, double gsd_m,
                      cv::Mat& bgr, cv::Mat& valid) const {
  const int level = level_for(gsd_m);
  detail::SourcePixels s = detail::resample(
      size, pixel_to_latlon, gsd_m, provider_->level_gsd_m(level), provider_->level_extent_px(level),
      [&](const std::vector<geo::LatLon>& p, std::vector<cv::Point2d>& out) { provider_->to_pixels(level, p, out); },
      [&](const cv::Rect& r) {
        auto [b, v] = mosaic(level, r);
        return detail::SourcePixels{b, v};
      });
  bgr = s.bgr;
  valid = s.valid;
}

std::vector<TileKey> tiles_near_polyline(const TileProvider& provider, int level, const std::vector<geo::LatLon>& polyline,
                                         double buffer_m) {
  std::vector<TileKey> out;
  if (polyline.empty()) return out;
  const int n = provider.tile_px();
  const double gsd = provider.level_gsd_m(level);
  const double half_diag_m = n * gsd * std::sqrt(0.5);
  const cv::Rect extent = provider.level_extent_px(level);
  std::set<TileKey> keys;
  // Work in the level's pixel grid, locally metric: distances in pixels times the local gsd.
  std::vector<cv::Point2d> px;
  provider.to_pixels(level, polyline, px);
  const double r_px = (buffer_m + half_diag_m) / gsd;
  for (size_t i = 0; i < px.size(); ++i) {
    const cv::Point2d a = px[i];
    const cv::Point2d b = i + 1 < px.size() ? px[i + 1] : px[i];
    if (!std::isfinite(a.x) || !std::isfinite(b.x) || !std::isfinite(a.y) || !std::isfinite(b.y)) continue;
    const int x0 = std::max(tile_index(std::min(a.x, b.x) - r_px, n), tile_index(extent.x, n));
    const int x1 = std::min(tile_index(std::max(a.x, b.x) + r_px, n), tile_index(extent.br().x - 1, n));
    const int y0 = std::max(tile_index(std::min(a.y, b.y) - r_px, n), tile_index(extent.y, n));
    const int y1 = std::min(tile_index(std::max(a.y, b.y) + r_px, n), tile_index(extent.br().y - 1, n));
    const cv::Point2d ab = b - a;
    const double len2 = ab.dot(ab);
    for (int ty = y0; ty <= y1; ++ty)
      for (int tx = x0; tx <= x1; ++tx) {
        const cv::Point2d c((tx + 0.5) * n - 0.5, (ty + 0.5) * n - 0.5);
        const double t = len2 > 0 ? std::clamp((c - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
        const cv::Point2d d = c - (a + t * ab);
        if (std::hypot(d.x, d.y) <= r_px) keys.insert({level, tx, ty});
      }
  }
  out.assign(keys.begin(), keys.end());
  return out;
}

size_t TiledMap::preload_corridor(const std::vector<geo::LatLon>& polyline, double buffer_m, double finest_gsd_m) {
  size_t count = 0;
  for (int level = finest_gsd_m > 0 ? level_for(finest_gsd_m) : 0; level < provider_->level_count(); ++level) {
    for (const TileKey& key : tiles_near_polyline(*provider_, level, polyline, buffer_m)) {
      {
        std::lock_guard lock(mutex_);
        if (preloaded_.count(key)) continue;
      }
      std::shared_ptr<const RawTile> raw;
      try {
        if (auto r = provider_->read(key)) raw = std::make_shared<const RawTile>(std::move(*r));
      } catch (const MapError& e) {
        spdlog::warn("preload: {}", e.what());
      }
      std::lock_guard lock(mutex_);
      ++counters_.disk_reads;
      preloaded_bytes_ += (raw ? raw->bytes() : 0) + 64;
      preloaded_.emplace(key, raw);
      ++count;
    }
  }
  std::lock_guard lock(mutex_);
  corridor_set_ = true;
  return count;
}

TiledMapStats TiledMap::stats() const {
  std::lock_guard lock(mutex_);
  TiledMapStats s = counters_;
  s.preloaded_tiles = preloaded_.size();
  s.preloaded_bytes = preloaded_bytes_;
  s.cached_tiles = lru_.size();
  s.cached_bytes = cached_bytes_;
  return s;
}

}  // namespace orthonav::maps

namespace orthonav::maps {

std::shared_ptr<TiledMap> open_tiled_map(const std::string& path, const TiledMapOptions& options) {
  const bool mbtiles = path.size() >= 8 && path.compare(path.size() - 8, 8, ".mbtiles") == 0;
  auto provider = mbtiles ? open_mbtiles_tiles(path) : open_gdal_tiles(path);
  return std::make_shared<TiledMap>(std::move(provider), options);
}

}  // namespace orthonav::maps
