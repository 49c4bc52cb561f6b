#include "maps/tile_import.hpp"

#include "maps/tile_check.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>
#include <ctime>
#include <set>

namespace orthonav::maps {

std::string utc_now_iso8601() {
  const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::vector<uint8_t> encode_tile(const cv::Mat& bgr, const cv::Mat& valid, int jpeg_quality) {
  std::vector<uint8_t> out;
  const bool full = valid.empty() || cv::countNonZero(valid) == static_cast<int>(valid.total());
  if (full) {
    cv::imencode(".jpg", bgr, out, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
  } else {
    cv::Mat bgra;
    std::vector<cv::Mat> ch;
    cv::split(bgr, ch);
    ch.push_back(valid);
    cv::merge(ch, bgra);
    cv::imencode(".png", bgra, out, {cv::IMWRITE_PNG_COMPRESSION, 6});
  }
  return out;
}

ImportReport import_raster(const std::string& raster_path, MbtilesStore& store, const ImportOptions& options) {
  // The raster is read through the tiled reader, so an orthophoto larger than RAM imports too.
  TiledMap map(open_gdal_tiles(raster_path), TiledMapOptions{size_t{128} << 20});
  if (const auto ce90 = options.accuracy_ce90_m ? options.accuracy_ce90_m : map.stated_accuracy_ce90_m())
    set_stated_accuracy(store, *ce90);
  const GeoBounds b = map.bounds();
  const double lat = b.center().lat_deg;
  ImportReport report;
  int z = options.zoom;
  if (z < 0) {
    z = 0;
    while (z < 22 && geo::ground_resolution_mpp(lat, z + 1) * 1.1 >= map.native_gsd_m()) ++z;
  }
  report.zoom = z;
  report.gsd_m = geo::ground_resolution_mpp(lat, z);
  const geo::TileXY nw = geo::tile_at({b.max_lat_deg, b.min_lon_deg}, z);
  const geo::TileXY se = geo::tile_at({b.min_lat_deg, b.max_lon_deg}, z);
  const size_t total = static_cast<size_t>(se.x - nw.x + 1) * static_cast<size_t>(se.y - nw.y + 1);
  const std::string now = utc_now_iso8601();
  const int n = geo::kTileSizePx;
  size_t done = 0;
  {
    MbtilesStore::Batch batch(store);
    for (int ty = nw.y; ty <= se.y; ++ty) {
      for (int tx = nw.x; tx <= se.x; ++tx, ++done) {
        cv::Mat bgr, valid;
        map.sample(
            cv::Size(n, n),
            [&](double u, double v) { return geo::global_px_to_latlon(tx * n + u + 0.5, ty * n + v + 0.5, z); },
            report.gsd_m, bgr, valid);
        if (cv::countNonZero(valid) == 0) continue;
        store.put_tile({tx, ty, z}, encode_tile(bgr, valid), {raster_path, now, options.capture_date, "ok: imported", ""});
        ++report.tiles;
        if (report.tiles % 256 == 0) batch.commit();
        if (options.on_progress && done % 64 == 0) options.on_progress(done, total);
      }
    }
  }
  const int min_zoom = options.min_zoom >= 0 ? options.min_zoom : std::max(0, z - 4);
  report.overview_tiles = build_overviews(store, z, min_zoom, "overview of " + raster_path);
  return report;
}

// Overviews are what the aircraft holds in RAM (M4): quality 80 keeps a 50 km corridor near 200 MB
// and leaves the gradients the matcher correlates intact (demo figures in docs/maps.md).
constexpr int kOverviewJpegQuality = 80;

size_t build_overviews(MbtilesStore& store, int from_zoom, int min_zoom, const std::string& source) {
  const int n = geo::kTileSizePx;
  size_t made = 0;
  const std::string now = utc_now_iso8601();
  for (int z = from_zoom - 1; z >= min_zoom; --z) {
    std::set<std::pair<int, int>> parents;
    for (const auto& t : store.tiles(z + 1)) parents.insert({t.x / 2, t.y / 2});
    MbtilesStore::Batch batch(store);
    for (const auto& [px, py] : parents) {
      // A tile fetched at this zoom (a fallback original) is better than one averaged from below.
      if (const auto prov = store.provenance({px, py, z}); prov && store.has_tile({px, py, z}) &&
                                                            prov->validation.rfind("ok: overview", 0) != 0)
        continue;
      cv::Mat bgr = cv::Mat::zeros(2 * n, 2 * n, CV_8UC3), valid = cv::Mat::zeros(2 * n, 2 * n, CV_8UC1);
      std::set<std::string> dates;  // an overview keeps its sources' capture date when they agree
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const geo::TileXY child{2 * px + dx, 2 * py + dy, z + 1};
          const auto bytes = store.tile(child);
          if (!bytes) continue;
          const auto prov = store.provenance(child);
          dates.insert(prov ? prov->capture_date : "unknown");
          const auto img = decode_tile(*bytes, n);
          if (!img) continue;
          const cv::Rect r(dx * n, dy * n, n, n);
          img->bgr.copyTo(bgr(r));
          img->valid.copyTo(valid(r));
        }
      cv::Mat small, small_valid;
      cv::resize(bgr, small, cv::Size(n, n), 0, 0, cv::INTER_AREA);
      // A coarse pixel is imagery only where all four of its source pixels are.
      cv::Mat vf;
      cv::resize(valid, vf, cv::Size(n, n), 0, 0, cv::INTER_AREA);
      small_valid = vf >= 255;
      if (cv::countNonZero(small_valid) == 0) continue;
      store.put_tile({px, py, z}, encode_tile(small, small_valid, kOverviewJpegQuality),
                     {source, now, dates.size() == 1 ? *dates.begin() : "unknown", "ok: overview", ""});
      if (++made % 256 == 0) batch.commit();
    }
  }
  return made;
}

void write_standard_metadata(MbtilesStore& store, const std::string& name, const std::string& attribution,
                             const std::string& description) {
  const auto zooms = store.zooms();
  if (zooms.empty()) return;
  const cv::Rect r = *store.tile_range(zooms.front());
  const geo::LatLon nw = geo::tile_nw_corner(r.x, r.y, zooms.front());
  const geo::LatLon se = geo::tile_nw_corner(r.x + r.width, r.y + r.height, zooms.front());
  char buf[160];
  std::snprintf(buf, sizeof buf, "%.7f,%.7f,%.7f,%.7f", nw.lon_deg, se.lat_deg, se.lon_deg, nw.lat_deg);
  store.set_metadata("bounds", buf);
  std::snprintf(buf, sizeof buf, "%.7f,%.7f,%d", (nw.lon_deg + se.lon_deg) / 2, (nw.lat_deg + se.lat_deg) / 2, zooms.back());
  store.set_metadata("center", buf);
  store.set_metadata("minzoom", std::to_string(zooms.back()));
  store.set_metadata("maxzoom", std::to_string(zooms.front()));
  store.set_metadata("format", "jpg");
  store.set_metadata("type", "baselayer");
  store.set_metadata("version", "1.3");
  if (!store.metadata("name")) store.set_metadata("name", name);
  if (!attribution.empty()) store.set_metadata("attribution", attribution);
  if (!description.empty()) store.set_metadata("description", description);
}

void set_stated_accuracy(MbtilesStore& store, double ce90_m) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f", ce90_m);
  parse_accuracy_ce90_m(buf, "--accuracy-ce90-m");  // throws unless plausible ("nan", "inf", "0.000" included)
  store.set_metadata(kAccuracyMetadataKey, buf);
}

}  // namespace orthonav::maps
