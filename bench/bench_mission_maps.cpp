// Mission-map figures (printed, not timed tests): fetch throughput from a loopback tile server;
// preload time and RSS of a synthetic 50 km x 4 km corridor at z18; window-cut p50/p99 from the
// cache along the route; RSS over a long replay on a store.
// Run on demand: build/bin/bench_mission_maps [--replay-seconds S] [--skip-replay] [--tmp DIR]
#include <malloc.h>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "maps/flight_plan.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tile_import.hpp"
#include "maps/tiled_map.hpp"
#include "replay/replay.hpp"
#include "sim/simulator.hpp"
#include "tilefetch/tile_fetcher.hpp"

// Last: <resolv.h>'s `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace fs = std::filesystem;
using namespace orthonav;
using Clock = std::chrono::steady_clock;

namespace {

double rss_mib() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0.0;
}

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double pct(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5))];
}

const std::string kFtan = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";

std::string ftan_store(const fs::path& tmp) {
  const std::string p = (tmp / "ftan.mbtiles").string();
  if (fs::exists(p)) return p;
  maps::MbtilesStore s(p, maps::MbtilesStore::Mode::kReadWrite);
  maps::ImportOptions o;
  o.min_zoom = 14;
  maps::import_raster(kFtan, s, o);
  return p;
}

void bench_fetch(const fs::path& tmp) {
  maps::MbtilesStore origin(ftan_store(tmp), maps::MbtilesStore::Mode::kReadOnly);
  httplib::Server srv;
  srv.Get(R"(/(\d+)/(\d+)/(\d+)\.jpg)", [&](const httplib::Request& req, httplib::Response& res) {
    const auto b = origin.tile({std::stoi(req.matches[2]), std::stoi(req.matches[3]), std::stoi(req.matches[1])});
    if (!b) {
      res.status = 404;
      return;
    }
    res.set_content(std::string(b->begin(), b->end()), "image/jpeg");
  });
  const int port = srv.bind_to_any_port("127.0.0.1");
  std::thread th([&] { srv.listen_after_bind(); });
  while (!srv.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const auto tiles = origin.tiles(18);
  for (int conns : {2, 8}) {
    const fs::path out = tmp / ("fetched_" + std::to_string(conns) + ".mbtiles");
    fs::remove(out);
    maps::MbtilesStore store(out.string(), maps::MbtilesStore::Mode::kReadWrite);
    tilefetch::TileSource src;
    src.name = "loopback";
    src.url_template = "http://127.0.0.1:" + std::to_string(port) + "/{z}/{x}/{y}.jpg";
    src.requests_per_s = 1e6;
    src.max_connections = conns;
    tilefetch::FetchOptions o;
    o.fallback_zoom = -1;
    o.max_parallel = 2 * conns;
    const auto r = tilefetch::fetch_tiles(store, src, tiles, o);
    std::printf("fetch (loopback, %d connections): %zu tiles, %.1f MB in %.2f s: %.0f tiles/s, %.1f MB/s (validated and stored)\n",
                conns, r.stored, r.bytes / 1e6, r.wall_s, static_cast<double>(r.stored) / r.wall_s, r.bytes / 1e6 / r.wall_s);
  }
  srv.stop();
  th.join();
}

// A 50 km x 4 km corridor at z18 whose tiles are the bundled orthophoto's, repeated (real JPEG
// content and sizes; the pixels do not join up, which preload and cutting do not care about).
std::string synthetic_corridor_store(const fs::path& tmp, std::vector<geo::LatLon>& route) {
  const geo::LatLon start{46.80, 9.90};
  route = {start, geo::destination(start, 90.0, 50000.0)};
  const std::string p = (tmp / "corridor_50km.mbtiles").string();
  if (fs::exists(p)) return p;
  maps::MbtilesStore src(ftan_store(tmp), maps::MbtilesStore::Mode::kReadOnly);
  maps::MbtilesStore dst(p, maps::MbtilesStore::Mode::kReadWrite);
  dst.set_corridor({route, 2000.0, {18, 17, 16, 15, 14}});
  for (int z = 18; z >= 14; --z) {
    const auto pool = src.tiles(z);
    std::vector<std::vector<uint8_t>> bytes;
    for (const auto& t : pool) bytes.push_back(*src.tile(t));
    maps::MbtilesStore::Batch batch(dst);
    size_t i = 0;
    for (const auto& t : maps::corridor_tiles(route, 2000.0, z)) {
      dst.put_tile(t, bytes[i++ % bytes.size()], {"synthetic", "", "unknown", "ok", ""});
      if (i % 2000 == 0) batch.commit();
    }
  }
  return p;
}

void bench_corridor(const fs::path& tmp) {
  std::vector<geo::LatLon> route;
  const auto t_make = Clock::now();
  const std::string store = synthetic_corridor_store(tmp, route);
  std::printf("synthetic 50 km x 4 km corridor store: %.0f MB on disk (made in %.1f s)\n",
              static_cast<double>(fs::file_size(store)) / 1e6, since(t_make));
  {
    maps::MbtilesStore s(store, maps::MbtilesStore::Mode::kReadOnly);
    for (int z : s.zooms())
      std::printf("  zoom %d: %zu tiles, %.0f MB\n", z, s.tile_count(z), static_cast<double>(s.tile_bytes(z)) / 1e6);
  }
  malloc_trim(0);  // what earlier stages freed goes back to the OS, so the RSS step is the preload's
  const double rss0 = rss_mib();
  maps::TiledMapOptions o;
  o.cache_budget_bytes = size_t{128} << 20;
  auto map = maps::open_tiled_map(store, o);
  const auto t0 = Clock::now();
  const size_t n = map->preload_corridor(route, 2000.0);
  const double preload_s = since(t0);
  const auto st = map->stats();
  std::printf("preload +/- 2 km, zooms serving >= %.1f m/px windows (17..14 here; the z18 originals stay on disk): %zu tiles, "
              "%.0f MB held, %.2f s; RSS %.0f -> %.0f MiB\n",
              maps::kDefaultPreloadFinestGsdM, n, static_cast<double>(st.preloaded_bytes) / 1e6, preload_s, rss0, rss_mib());

  // Fly the route at 25 m/s with a coarse (2.5 m/px, 1 km) and a fine (1 m/px, 1 km) window per
  // keyframe, one keyframe a second, heading changing: what the matcher asks for.
  std::vector<double> coarse_ms, fine_ms;
  const auto reads0 = map->stats().disk_reads;
  for (int k = 0; k < 2000; ++k) {
    const geo::LatLon p = geo::destination(route[0], 90.0, 25.0 * k);
    auto ta = Clock::now();
    map->window({geo::destination(p, 0, 300.0 * std::sin(k * 0.05)), 2.5, 0.0, 400, 400});
    coarse_ms.push_back(since(ta) * 1e3);
    ta = Clock::now();
    map->window({p, 1.0, 0.0, 1000, 1000});
    fine_ms.push_back(since(ta) * 1e3);
  }
  const auto s2 = map->stats();
  std::printf("window cut along the route (2000 keyframes): 1 km at 2.5 m/px p50 %.2f / p99 %.2f ms; 1 km at 1.0 m/px p50 %.2f "
              "/ p99 %.2f ms; disk reads in flight %llu; decoded cache %.0f MB (budget %zu MB), RSS %.0f MiB\n",
              pct(coarse_ms, 0.5), pct(coarse_ms, 0.99), pct(fine_ms, 0.5), pct(fine_ms, 0.99),
              static_cast<unsigned long long>(s2.disk_reads - reads0), static_cast<double>(s2.cached_bytes) / 1e6,
              o.cache_budget_bytes >> 20, rss_mib());
  map.reset();
}

void bench_replay(const fs::path& tmp, double seconds) {
  const std::string store = ftan_store(tmp);
  sim::SimConfig c;
  c.map_path = kFtan;
  c.route_file = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";
  c.duration_s = seconds;
  c.altitude_agl_m = 400;
  c.speed_mps = 25;
  c.ground_elevation_m = 1650;
  c.out_dir = tmp / "long_flight";
  c.name = "bench_mission_maps long flight";
  std::printf("simulating %.0f s (%.0f frames)...\n", seconds, seconds * 3);
  fs::remove_all(c.out_dir);
  sim::simulate(c);
  std::vector<std::pair<double, double>> rss;
  std::atomic<bool> done{false};
  const auto t0 = Clock::now();
  std::thread sampler([&] {
    while (!done) {
      rss.push_back({since(t0), rss_mib()});
      std::this_thread::sleep_for(std::chrono::seconds(2));
    }
  });
  replay::ReplayOptions opts;
  opts.map_override = store;
  const auto r = replay::replay_dataset(c.out_dir, tmp / "long_flight_replay", opts);
  done = true;
  sampler.join();
  std::printf("replay on the store: %d frames, within 20 m %.1f %%, median %.1f m; RSS (MiB) over the replay:", r.score.frames,
              100.0 * r.score.within_20m, r.score.median_m);
  for (size_t i = 0; i < rss.size(); i += std::max<size_t>(1, rss.size() / 10)) std::printf(" %.0fs:%.0f", rss[i].first, rss[i].second);
  std::printf(" end:%.0f\n", rss.back().second);
}

}  // namespace

int main(int argc, char** argv) {
  fs::path tmp = fs::temp_directory_path() / "orthonav_bench_maps";
  double replay_s = 1000.0;
  bool skip_replay = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--replay-seconds") && i + 1 < argc) replay_s = std::stod(argv[++i]);
    else if (!std::strcmp(argv[i], "--skip-replay")) skip_replay = true;
    else if (!std::strcmp(argv[i], "--tmp") && i + 1 < argc) tmp = argv[++i];
  }
  fs::create_directories(tmp);
  bench_corridor(tmp);
  bench_fetch(tmp);
  if (!skip_replay) bench_replay(tmp, replay_s);
  return 0;
}
