// Mission maps: flight plan readers, corridor tiles, the MBTiles store, tile validation, the
// tiled map (bounded memory, preload, fallback zoom) against the in-RAM GeoTIFF reader, and the
// matcher's fix from a store against the fix from the GeoTIFF it was imported from.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sqlite3.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "maps/flight_plan.hpp"
#include "maps/geo_raster.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tile_check.hpp"
#include "maps/tile_import.hpp"
#include "maps/tiled_map.hpp"
#include "vision/cpu_matcher.hpp"
#include "maps_test_support.hpp"
#include "vision_test_support.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_maps_store");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

const std::string& kFtan = maps::mtest::kFtan;

fs::path temp_dir(const std::string& name) {
  const fs::path d = kTempRoot / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void write(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

// The bundled orthophoto imported once for all test processes (z18, overviews to z15).
const std::string& ftan_store() {
  static const std::string path = maps::mtest::cached_ftan_store(15);
  return path;
}

std::vector<uint8_t> jpeg_of(const cv::Mat& img, int quality = 90) {
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out, {cv::IMWRITE_JPEG_QUALITY, quality});
  return out;
}

cv::Mat noise_tile(int seed) {
  cv::Mat m(256, 256, CV_8UC3);
  cv::RNG rng(static_cast<uint64_t>(seed));
  rng.fill(m, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(m, m, cv::Size(5, 5), 1.5);
  return m;
}

// Mean absolute grey difference and the phase-correlation shift (px) between two windows.
std::pair<double, double> grey_diff_and_shift(const maps::MapWindow& a, const maps::MapWindow& b) {
  cv::Mat ga, gb, diff;
  cv::cvtColor(a.image, ga, cv::COLOR_BGR2GRAY);
  cv::cvtColor(b.image, gb, cv::COLOR_BGR2GRAY);
  cv::absdiff(ga, gb, diff);
  const cv::Point2d shift = cv::phaseCorrelate(cv::Mat_<float>(ga), cv::Mat_<float>(gb));
  return {cv::mean(diff)[0], std::hypot(shift.x, shift.y)};
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Flight plans

TEST(FlightPlan, ReadsQgcPlanWithHomeWaypointsAndSurvey) {
  const fs::path d = temp_dir("plan");
  write(d / "m.plan", R"({"fileType": "Plan", "mission": {"plannedHomePosition": [46.80, 10.22, 1700],
    "items": [
      {"type": "SimpleItem", "command": 22, "params": [0, 0, 0, null, 46.801, 10.221, 100]},
      {"type": "SimpleItem", "command": 178, "params": [1, 20, -1, 0, 0, 0, 0]},
      {"type": "SimpleItem", "command": 16, "params": [0, 0, 0, null, 46.805, 10.230, 400]},
      {"type": "ComplexItem", "complexItemType": "survey", "polygon": [[46.81, 10.24], [46.82, 10.24], [46.82, 10.25]]}
    ]}})");
  const auto p = maps::read_flight_plan((d / "m.plan").string());
  EXPECT_EQ(p.format, "qgc-plan");
  ASSERT_EQ(p.waypoints.size(), 6u);  // home, takeoff, waypoint, 3 survey corners; the speed change has no position
  EXPECT_DOUBLE_EQ(p.waypoints[0].lat_deg, 46.80);
  EXPECT_DOUBLE_EQ(p.waypoints[2].lon_deg, 10.230);
  EXPECT_DOUBLE_EQ(p.waypoints[5].lon_deg, 10.25);
}

TEST(FlightPlan, ReadsWaypointFileCsvKmlAndGpx) {
  const fs::path d = temp_dir("plan2");
  write(d / "m.waypoints",
        "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t46.800000\t10.220000\t1700\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t46.801\t10.221\t100\t1\n2\t0\t3\t178\t0\t20\t0\t0\t0\t0\t0\t1\n"
        "3\t0\t3\t16\t0\t0\t0\t0\t46.805\t10.230\t400\t1\n");
  auto p = maps::read_flight_plan((d / "m.waypoints").string());
  EXPECT_EQ(p.format, "qgc-wpl");
  ASSERT_EQ(p.waypoints.size(), 3u);
  EXPECT_DOUBLE_EQ(p.waypoints[2].lat_deg, 46.805);

  write(d / "r.csv", "# a route\nlat_deg,lon_deg,alt_agl_m\n46.8,10.22,400\n46.81,10.23,400\n");  // the simulator's route format
  p = maps::read_flight_plan((d / "r.csv").string());
  ASSERT_EQ(p.waypoints.size(), 2u);
  EXPECT_DOUBLE_EQ(p.waypoints[1].lon_deg, 10.23);

  write(d / "r.kml", R"(<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><name>route</name>
<LineString><coordinates>10.22,46.80,0 10.23,46.81,0 10.24,46.815,0</coordinates></LineString></Placemark></Document></kml>)");
  p = maps::read_flight_plan((d / "r.kml").string());
  ASSERT_EQ(p.waypoints.size(), 3u);
  EXPECT_NEAR(p.waypoints[2].lat_deg, 46.815, 1e-9);
  EXPECT_NEAR(p.waypoints[2].lon_deg, 10.24, 1e-9);

  write(d / "r.gpx", R"(<?xml version="1.0"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
<wpt lat="46.9" lon="10.5"><name>unrelated POI</name></wpt>
<rte><rtept lat="46.80" lon="10.22"/><rtept lat="46.81" lon="10.23"/></rte></gpx>)");
  p = maps::read_flight_plan((d / "r.gpx").string());
  ASSERT_EQ(p.waypoints.size(), 2u) << "a GPX mission is its route, not its loose waypoints";
  EXPECT_NEAR(p.waypoints[1].lat_deg, 46.81, 1e-9);
}

TEST(FlightPlan, BadFilesNameTheFileAndLine) {
  const fs::path d = temp_dir("plan3");
  write(d / "bad.csv", "46.8,10.22\nforty-six,ten\n");
  try {
    maps::read_flight_plan((d / "bad.csv").string());
    FAIL();
  } catch (const maps::MapError& e) {
    EXPECT_NE(std::string(e.what()).find("line 2"), std::string::npos) << e.what();
  }
  write(d / "bad.waypoints", "QGC WPL 110\n0\t1\t0\t16\n");
  EXPECT_THROW(maps::read_flight_plan((d / "bad.waypoints").string()), maps::MapError);
  write(d / "bad.plan", "{\"mission\": ");
  EXPECT_THROW(maps::read_flight_plan((d / "bad.plan").string()), maps::MapError);
  write(d / "empty.plan", R"({"mission": {"items": []}})");
  EXPECT_THROW(maps::read_flight_plan((d / "empty.plan").string()), maps::MapError);
  EXPECT_THROW(maps::read_flight_plan((d / "missing.csv").string()), maps::MapError);
}

TEST(Corridor, TilesCoverTheBufferAndNothingFarFromIt) {
  const std::vector<geo::LatLon> line{{46.80, 10.20}, {46.80, 10.33}, {46.85, 10.33}};  // ~10 km + ~5.6 km
  const double buffer = 1000.0;
  const int z = 16;
  const auto tiles = maps::corridor_tiles(line, buffer, z);
  ASSERT_FALSE(tiles.empty());
  const double side = geo::ground_resolution_mpp(46.8, z) * 256;
  // Every point within the buffer lies in a listed tile.
  std::set<std::pair<int, int>> have;
  for (const auto& t : tiles) have.insert({t.x, t.y});
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 1), off(-buffer, buffer);
  for (int i = 0; i < 500; ++i) {
    const size_t seg = i % 2;
    const geo::LatLon a = line[seg], b = line[seg + 1];
    const double f = u(rng);
    const geo::LatLon on{a.lat_deg + f * (b.lat_deg - a.lat_deg), a.lon_deg + f * (b.lon_deg - a.lon_deg)};
    const geo::LatLon p = geo::destination(geo::destination(on, 0.0, off(rng) * 0.7), 90.0, off(rng) * 0.7);
    const auto t = geo::tile_at(p, z);
    EXPECT_TRUE(have.count({t.x, t.y})) << "point " << p.lat_deg << "," << p.lon_deg << " not covered";
  }
  // And the count is about the buffered area (length x 2 buffer + end caps) plus one tile of margin.
  const double length = geo::distance_m(line[0], line[1]) + geo::distance_m(line[1], line[2]);
  const double area = length * 2 * (buffer + side / 2) + M_PI * (buffer + side / 2) * (buffer + side / 2);
  EXPECT_GT(static_cast<double>(tiles.size()), 0.8 * area / (side * side));
  EXPECT_LT(static_cast<double>(tiles.size()), 1.6 * area / (side * side));
  const auto plan = maps::plan_corridor(line, buffer, {19, 18}, 20e3);
  ASSERT_EQ(plan.zooms.size(), 2u);
  EXPECT_NEAR(plan.zooms[0].gsd_m, geo::ground_resolution_mpp(plan.mean_lat_deg, 19), 1e-9);
  EXPECT_NEAR(static_cast<double>(plan.zooms[0].tiles) / static_cast<double>(plan.zooms[1].tiles), 4.0, 0.6);
  EXPECT_NEAR(plan.route_length_m, length, 1.0);
}

// ---------------------------------------------------------------------------------------------
// Store

TEST(MbtilesStore, StoresTilesInTmsRowsWithMetadataProvenanceAndMisses) {
  const fs::path d = temp_dir("store");
  const std::string p = (d / "s.mbtiles").string();
  const geo::TileXY t{1000, 300, 11};
  const auto bytes = jpeg_of(noise_tile(1));
  {
    maps::MbtilesStore s(p, maps::MbtilesStore::Mode::kReadWrite);
    s.put_tile(t, bytes, {"test-source", "2026-12-17T00:00:00Z", "2025-06-01", "ok", ""});
    s.set_metadata("name", "test");
    s.set_corridor({{{46.8, 10.2}, {46.9, 10.3}}, 1500.0, {19, 18}});
    s.record_miss({1001, 300, 11}, {"test-source", "now", "", "missing: HTTP 404", ""});
  }
  maps::MbtilesStore s(p, maps::MbtilesStore::Mode::kReadOnly);
  ASSERT_TRUE(s.has_tile(t));
  EXPECT_EQ(*s.tile(t), bytes);
  EXPECT_FALSE(s.has_tile({1001, 300, 11}));
  EXPECT_TRUE(s.is_known({1001, 300, 11}));
  EXPECT_FALSE(s.is_known({1002, 300, 11}));
  EXPECT_EQ(s.provenance(t)->capture_date, "2025-06-01");
  EXPECT_EQ(s.provenance(t)->content_hash, maps::hex64(maps::fnv1a64(bytes)));
  EXPECT_EQ(*s.metadata("name"), "test");
  ASSERT_TRUE(s.corridor().has_value());
  EXPECT_EQ(s.corridor()->polyline.size(), 2u);
  EXPECT_DOUBLE_EQ(s.corridor()->buffer_m, 1500.0);
  EXPECT_EQ(s.zooms(), std::vector<int>{11});
  EXPECT_EQ(s.tiles(11), std::vector<geo::TileXY>{t});
  // MBTiles counts rows from the south: read the raw table as another MBTiles reader would.
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open_v2(p.c_str(), &db, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(db, "SELECT tile_row FROM tiles WHERE zoom_level = 11 AND tile_column = 1000", -1, &st, nullptr);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(st, 0), (1 << 11) - 1 - 300);
  sqlite3_finalize(st);
  sqlite3_close(db);
}

TEST(MbtilesStore, RefusesFilesThatAreNotStores) {
  const fs::path d = temp_dir("store_bad");
  write(d / "junk.mbtiles", std::string(4096, 'x'));
  EXPECT_THROW(maps::MbtilesStore((d / "junk.mbtiles").string(), maps::MbtilesStore::Mode::kReadOnly), maps::MapError);
  EXPECT_THROW(maps::MbtilesStore((d / "none.mbtiles").string(), maps::MbtilesStore::Mode::kReadOnly), maps::MapError);
  EXPECT_THROW(maps::MbtilesStore((d / "no/such/dir/x.mbtiles").string(), maps::MbtilesStore::Mode::kReadWrite), maps::MapError);
  {  // a store without tiles opens, but is no map
    maps::MbtilesStore s((d / "empty.mbtiles").string(), maps::MbtilesStore::Mode::kReadWrite);
  }
  EXPECT_THROW(maps::open_tiled_map((d / "empty.mbtiles").string()), maps::MapError);
}

// ---------------------------------------------------------------------------------------------
// Tile validation

TEST(TileCheck, ClassifiesWhatServersReallySend) {
  const cv::Mat img = noise_tile(2);
  const auto jpg = jpeg_of(img);
  EXPECT_EQ(maps::check_tile_bytes(jpg).verdict, maps::TileVerdict::kOk);
  std::vector<uint8_t> png;
  cv::imencode(".png", img, png);
  EXPECT_EQ(maps::check_tile_bytes(png).verdict, maps::TileVerdict::kOk);
  EXPECT_EQ(maps::check_tile_bytes({}).verdict, maps::TileVerdict::kEmpty);
  EXPECT_EQ(maps::check_tile_bytes(std::vector<uint8_t>(jpg.begin(), jpg.begin() + static_cast<long>(jpg.size() / 2))).verdict,
            maps::TileVerdict::kTruncated);
  EXPECT_EQ(maps::check_tile_bytes(std::vector<uint8_t>(png.begin(), png.end() - 20)).verdict, maps::TileVerdict::kTruncated);
  const std::string html = "<!DOCTYPE html><html><body>Rate limit exceeded</body></html>";
  const auto h = maps::check_tile_bytes(std::vector<uint8_t>(html.begin(), html.end()));
  EXPECT_EQ(h.verdict, maps::TileVerdict::kNotImage);
  EXPECT_NE(h.detail.find("HTML"), std::string::npos);
  const std::string json = R"({"error": {"code": 403, "message": "API key not valid"}})";
  EXPECT_EQ(maps::check_tile_bytes(std::vector<uint8_t>(json.begin(), json.end())).verdict, maps::TileVerdict::kNotImage);
  EXPECT_EQ(maps::check_tile_bytes(jpeg_of(cv::Mat(256, 256, CV_8UC3, cv::Scalar(200, 200, 200)))).verdict, maps::TileVerdict::kBlank);
  EXPECT_EQ(maps::check_tile_bytes(jpeg_of(noise_tile(3)(cv::Rect(0, 0, 128, 128)).clone())).verdict, maps::TileVerdict::kWrongSize);
  auto corrupt = jpg;
  for (size_t i = 20; i < corrupt.size() - 2; ++i) corrupt[i] = 0x00;  // markers destroyed, end kept
  const auto c = maps::check_tile_bytes(corrupt);
  EXPECT_FALSE(c.ok());

  maps::PlaceholderDetector det(3);
  EXPECT_FALSE(det.observe(42));
  EXPECT_FALSE(det.observe(42));
  EXPECT_TRUE(det.observe(42));
  EXPECT_TRUE(det.just_became(42));
  EXPECT_TRUE(det.observe(42));
  EXPECT_FALSE(det.just_became(42));
  EXPECT_FALSE(det.is_placeholder(7));
}

// ---------------------------------------------------------------------------------------------
// Tiled map

TEST(TiledMap, GeoTiffWindowsAreIdenticalToTheInRamReader) {
  const maps::GeoRaster ram = maps::GeoRaster::open(kFtan);
  const auto tiled = maps::open_tiled_map(kFtan);
  EXPECT_NEAR(tiled->native_gsd_m(), ram.native_gsd_m(), 1e-9);
  const geo::LatLon c = ram.bounds().center();
  struct Case {
    double de, dn, gsd, bearing;
    int w, h;
  };
  const double native = ram.native_gsd_m();
  // Up to 2x the native resolution the tiled map cuts from level 0 and must equal the RAM reader
  // bit for bit (blur margin included); windows over the raster's edge included.
  const Case cases[] = {{0, 0, native, 0, 400, 300},         {300, -200, 1.2 * native, 0.3, 512, 512},
                        {-900, 400, 1.6 * native, -1.0, 333, 257}, {1700, 0, native * 1.9, 0, 600, 600},
                        {0, 1600, native, 2.0, 700, 500},     {-2300, -1500, 1.5 * native, 0.0, 400, 400}};
  for (const auto& k : cases) {
    const maps::WindowRequest r{geo::destination(geo::destination(c, 90, k.de), 0, k.dn), k.gsd, k.bearing, k.w, k.h};
    const maps::MapWindow a = ram.window(r), b = tiled->window(r);
    EXPECT_EQ(cv::norm(a.image, b.image, cv::NORM_INF), 0.0) << "gsd " << k.gsd << " at " << k.de << "," << k.dn;
    EXPECT_EQ(cv::norm(a.valid, b.valid, cv::NORM_INF), 0.0);
    EXPECT_DOUBLE_EQ(a.valid_fraction, b.valid_fraction);
  }
  // Coarser windows come from a coarser level: not bit-identical, but the same picture.
  for (double gsd : {4.0 * native, 9.0 * native}) {
    const maps::WindowRequest r{c, gsd, 0.2, 400, 400};
    const auto [diff, shift_px] = grey_diff_and_shift(ram.window(r), tiled->window(r));
    EXPECT_LT(diff, 4.0) << "gsd " << gsd;
    EXPECT_LT(shift_px, 0.2) << "gsd " << gsd;
  }
  // Outside the map: an empty window, as from the RAM reader.
  const maps::MapWindow far = tiled->window({{47.5, 11.0}, 1.0, 0, 64, 64});
  EXPECT_EQ(far.valid_fraction, 0.0);
  EXPECT_FALSE(tiled->has_imagery_at({47.5, 11.0}));
  EXPECT_TRUE(tiled->has_imagery_at(c));
}

TEST(TiledMap, StoreImportedFromTheGeoTiffGivesTheSameWindowsAndTheSameFix) {
  const maps::GeoRaster ram = maps::GeoRaster::open(kFtan);
  const auto store = maps::open_tiled_map(ftan_store());
  {
    maps::MbtilesStore s(ftan_store(), maps::MbtilesStore::Mode::kReadOnly);
    EXPECT_EQ(s.zooms(), (std::vector<int>{18, 17, 16, 15}));
    EXPECT_EQ(s.provenance(s.tiles(18).front())->capture_date, "2021-07-01");
    EXPECT_EQ(*s.metadata("format"), "jpg");
    EXPECT_TRUE(s.metadata("bounds").has_value());
  }
  const geo::LatLon c = ram.bounds().center();
  // Web-mercator tiles resample the survey once more (and JPEG-compress it): the same picture to
  // within a few grey levels and a tenth of a pixel.
  for (double gsd : {ram.native_gsd_m(), 1.0, 2.5, 6.0}) {
    const maps::WindowRequest r{geo::destination(c, 45, 500), gsd, 0.4, 384, 384};
    const maps::MapWindow a = ram.window(r), b = store->window(r);
    const auto [diff, shift_px] = grey_diff_and_shift(a, b);
    EXPECT_LT(diff, 5.0) << "gsd " << gsd;
    EXPECT_LT(shift_px * gsd, 0.1) << "gsd " << gsd << " shift (m)";
    EXPECT_NEAR(b.valid_fraction, a.valid_fraction, 0.03) << "gsd " << gsd;
  }
  // The matcher's fix from the store equals its fix from the GeoTIFF.
  vision::CpuSatelliteMatcher matcher;
  std::mt19937 rng(5);
  vision::vtest::TrialOptions to;
  to.min_height_m = 400, to.max_height_m = 600;
  int compared = 0;
  for (int i = 0; i < 6; ++i) {
    const auto trial = vision::vtest::make_trial(ram, vision::vtest::test_camera(), rng, to);
    const auto fa = matcher.match(trial.request, ram);
    const auto fb = matcher.match(trial.request, *store);
    EXPECT_EQ(fa.ok, fb.ok) << fa.detail << " / " << fb.detail;
    if (fa.ok && fb.ok) {
      ++compared;
      EXPECT_LT(geo::horizontal_error_m(fa.position, fb.position), 0.5);
      EXPECT_LT(geo::horizontal_error_m(fb.position, trial.truth), 10.0);
    }
  }
  EXPECT_GE(compared, 4);
}

TEST(TiledMap, MemoryStaysWithinItsBudgetAndThePreloadedCorridorNeedsNoDisk) {
  maps::TiledMapOptions o;
  o.cache_budget_bytes = size_t{8} << 20;  // 8 MB: ~40 decoded tiles
  const auto map = maps::open_tiled_map(ftan_store(), o);
  const geo::LatLon c = map->bounds().center();
  // A route through the middle of the store, preloaded with 600 m on each side.
  const std::vector<geo::LatLon> route{geo::destination(c, 270, 1500), geo::destination(c, 90, 1500)};
  const size_t preloaded = map->preload_corridor(route, 600.0);
  EXPECT_GT(preloaded, 100u);
  const auto before = map->stats();
  EXPECT_EQ(before.disk_reads, preloaded);
  // Fly the route: every window cut inside the corridor comes from RAM.
  for (int i = 0; i <= 60; ++i) {
    const geo::LatLon p = geo::destination(route[0], 90, 3000.0 * i / 60);
    map->window({p, 1.2, 0.1 * i, 512, 512});
    map->window({geo::destination(p, 0, 150), 3.0, 0.0, 200, 200});
  }
  auto s = map->stats();
  EXPECT_EQ(s.disk_reads, before.disk_reads) << "no disk I/O inside the preloaded corridor";
  EXPECT_LE(s.cached_bytes, o.cache_budget_bytes);
  EXPECT_GT(s.evictions, 0u);
  EXPECT_GT(s.hits, 0u);
  // Leaving the corridor degrades to lazy loads, counted.
  map->window({geo::destination(c, 0, 1250), 1.0, 0.0, 200, 200});
  s = map->stats();
  EXPECT_GT(s.disk_reads_after_preload, 0u);
  EXPECT_EQ(s.disk_reads, before.disk_reads + s.disk_reads_after_preload);
}

TEST(TiledMap, CoarserZoomStandsInWhereTheFinestHasNoImagery) {
  const fs::path d = temp_dir("fallback");
  const std::string p = (d / "f.mbtiles").string();
  maps::MbtilesStore src(ftan_store(), maps::MbtilesStore::Mode::kReadOnly);
  const geo::TileXY parent = src.tiles(17)[src.tiles(17).size() / 2];
  {
    maps::MbtilesStore s(p, maps::MbtilesStore::Mode::kReadWrite);
    for (int z : {18, 17})
      for (const auto& t : src.tiles(z)) {
        const bool hole = z == 18 && (t.x >> 1) == parent.x && (t.y >> 1) == parent.y && ((t.x & 1) == 0);
        if (!hole) s.put_tile(t, *src.tile(t), {});
      }
  }
  const auto full = maps::open_tiled_map(ftan_store());
  const auto holed = maps::open_tiled_map(p);
  // Centre of the left half of the parent tile: missing at z18, present at z17.
  const geo::LatLon nw = geo::tile_nw_corner(parent.x * 2, parent.y * 2, 18);
  const geo::LatLon se = geo::tile_nw_corner(parent.x * 2 + 1, parent.y * 2 + 2, 18);
  const geo::LatLon mid{(nw.lat_deg + se.lat_deg) / 2, (nw.lon_deg + se.lon_deg) / 2};
  const maps::WindowRequest r{mid, holed->native_gsd_m(), 0.0, 100, 100};
  const auto a = full->window(r), b = holed->window(r);
  EXPECT_GT(b.valid_fraction, 0.99) << "the z17 parent fills the z18 hole";
  const auto [diff, shift_px] = grey_diff_and_shift(a, b);
  EXPECT_LT(diff, 12.0) << "at half the resolution, but the same ground";
  EXPECT_GT(diff, 0.5) << "it is the coarser tile, not the original";
  EXPECT_LT(shift_px, 0.5);
}

TEST(TiledMap, CorruptTilesAreServedAsNoImageryAndCounted) {
  const fs::path d = temp_dir("corrupt");
  const std::string p = (d / "c.mbtiles").string();
  maps::MbtilesStore src(ftan_store(), maps::MbtilesStore::Mode::kReadOnly);
  const auto tiles = src.tiles(18);
  {
    maps::MbtilesStore s(p, maps::MbtilesStore::Mode::kReadWrite);
    for (size_t i = 0; i < tiles.size(); ++i) {
      auto bytes = *src.tile(tiles[i]);
      if (i % 3 == 0) bytes.resize(bytes.size() / 3);  // truncated
      if (i % 3 == 1) bytes.assign(100, 0x42);         // garbage
      s.put_tile(tiles[i], bytes, {});
    }
  }
  const auto map = maps::open_tiled_map(p);
  const maps::MapWindow w = map->window({map->bounds().center(), 1.0, 0.0, 800, 800});
  const auto s = map->stats();
  EXPECT_GT(s.decode_errors, 0u);
  EXPECT_GT(w.valid_fraction, 0.0);
  EXPECT_LT(w.valid_fraction, 0.9);
}
