// `orthonav maps ...`: the operator's pre-flight imagery steps. plan (what a corridor needs),
// fetch (download it into an MBTiles store), import (tile an orthophoto into one), verify (re-check
// a store and list its holes), info.
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "commands.hpp"
#include "maps/flight_plan.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tile_check.hpp"
#include "maps/tile_import.hpp"
#include "tilefetch/tile_fetcher.hpp"

namespace fs = std::filesystem;

namespace orthonav::app {

namespace {

std::atomic<bool> g_cancel{false};
extern "C" void on_sigint(int) { g_cancel = true; }

fs::path default_profiles() { return data_dir() / "tile_sources.yaml"; }

std::string mb(double bytes) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f MB", bytes / 1e6);
  return b;
}

struct CorridorArgs {
  std::string plan;
  double buffer_m = 2000.0;
  int zoom = 19;
  int fallback_zoom = 18;
};

void add_corridor_options(CLI::App* cmd, CorridorArgs& a, bool plan_required) {
  auto* o = cmd->add_option("--plan", a.plan, "flight plan: QGC .plan, QGC WPL 110 (.waypoints), KML, GPX or a lat_deg,lon_deg CSV")
                ->check(CLI::ExistingFile);
  if (plan_required) o->required();
  cmd->add_option("--buffer-m", a.buffer_m, "corridor half-width around the route")->default_val(2000.0)->check(CLI::Range(0.0, 50000.0));
  cmd->add_option("--zoom", a.zoom, "preferred zoom (19 ~ 0.3 m/px at mid latitudes)")->default_val(19)->check(CLI::Range(10, 21));
  cmd->add_option("--fallback-zoom", a.fallback_zoom, "zoom fetched where the preferred one has no imagery (-1: none)")
      ->default_val(18)->check(CLI::Range(-1, 21));
}

std::vector<geo::LatLon> plan_polyline(const std::string& path) {
  const maps::FlightPlan p = maps::read_flight_plan(path);
  std::cout << "plan: " << p.path << " (" << p.format << "), " << p.waypoints.size() << " points\n";
  return p.waypoints;
}

void add_plan(CLI::App* group, Action& action) {
  auto* cmd = group->add_subcommand("plan", "print what a flight plan's imagery corridor needs: area, tiles per zoom, bytes, resolution");
  auto a = std::make_shared<CorridorArgs>();
  auto tile_kb = std::make_shared<double>(20.0);
  add_corridor_options(cmd, *a, true);
  cmd->add_option("--tile-kb", *tile_kb, "assumed mean tile size for the byte estimate")->default_val(20.0);
  cmd->callback([&action, a, tile_kb] {
    action = [a, tile_kb] {
      const auto line = plan_polyline(a->plan);
      std::vector<int> zooms;
      for (int z = a->zoom; z >= std::max(0, a->zoom - 4); --z) zooms.push_back(z);
      const maps::CorridorPlan cp = maps::plan_corridor(line, a->buffer_m, zooms, *tile_kb * 1000.0);
      std::printf("route %.1f km, corridor +/- %.0f m, %.1f km2 of tiles at mean latitude %.4f deg\n", cp.route_length_m / 1000,
                  cp.buffer_m, cp.area_km2, cp.mean_lat_deg);
      std::printf("%6s %10s %10s %12s %s\n", "zoom", "tiles", "m/px", "bytes (est.)", "");
      double total = 0;
      for (const auto& z : cp.zooms) {
        total += z.bytes_expected;
        std::printf("%6d %10zu %10.3f %12s %s\n", z.zoom, z.tiles, z.gsd_m, mb(z.bytes_expected).c_str(),
                    z.gsd_m <= 0.5 ? "meets M2 (<= 0.5 m/px)" : "coarser than 0.5 m/px");
      }
      std::printf("fetch stores zoom %d (fallback %d where it has no imagery) and builds the coarser zooms from it: about %s\n",
                  a->zoom, a->fallback_zoom, mb(cp.zooms.front().bytes_expected * 4.0 / 3.0).c_str());
      return 0;
    };
  });
}

void add_fetch(CLI::App* group, Action& action) {
  auto* cmd = group->add_subcommand("fetch", "download a flight plan's corridor into an MBTiles store (resumable: run it again)");
  auto a = std::make_shared<CorridorArgs>();
  auto source = std::make_shared<std::string>();
  auto key = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto profiles = std::make_shared<std::string>(default_profiles().string());
  auto min_zoom = std::make_shared<int>(-1);
  auto opts = std::make_shared<tilefetch::FetchOptions>();
  auto rate = std::make_shared<double>(0.0);
  auto connections = std::make_shared<int>(0);
  add_corridor_options(cmd, *a, true);
  cmd->add_option("--source", *source, "URL template ({z}/{x}/{y}, {q}, {s}, {key}) or a profile name from --profiles")->required();
  cmd->add_option("--key", *key, "API key or token (default: $ORTHONAV_TILE_KEY)");
  cmd->add_option("--out", *out, "the .mbtiles store to create or resume")->required();
  cmd->add_option("--profiles", *profiles, "tile source profiles (YAML)");
  cmd->add_option("--min-zoom", *min_zoom, "build overviews down to this zoom (default: zoom - 4)");
  cmd->add_option("--rate", *rate, "requests per second (default: the profile's)");
  cmd->add_option("--connections", *connections, "connections to the host (default: the profile's)");
  cmd->add_option("--attempts", opts->max_attempts, "attempts per tile before it is a hole")->default_val(6);
  cmd->add_option("--timeout-s", opts->timeout_s, "per request")->default_val(30.0);
  cmd->add_option("--stall-s", opts->stall_s, "drop a request that sends nothing for this long")->default_val(10.0);
  cmd->add_option("--backoff-s", opts->backoff_base_s, "first retry delay (doubles, with jitter)")->default_val(0.5);
  auto ce90 = std::make_shared<double>(0.0);
  const CLI::Option* ce90_given =
      cmd->add_option("--accuracy-ce90-m", *ce90, "the imagery's stated horizontal accuracy, CE90 in metres (the provider's)");
  cmd->callback([&action, a, source, key, out, profiles, min_zoom, opts, rate, connections, ce90, ce90_given] {
    action = [a, source, key, out, profiles, min_zoom, opts, rate, connections, ce90, ce90_given] {
      tilefetch::TileSource src = tilefetch::resolve_source(*source, *profiles);
      if (*rate > 0) src.requests_per_s = *rate;
      if (*connections > 0) src.max_connections = *connections;
      if (a->zoom > src.max_zoom)
        throw std::runtime_error("source '" + src.name + "' serves up to zoom " + std::to_string(src.max_zoom) + ", not " +
                                 std::to_string(a->zoom));
      tilefetch::FetchOptions o = *opts;
      o.key = !key->empty() ? *key : (std::getenv("ORTHONAV_TILE_KEY") ? std::getenv("ORTHONAV_TILE_KEY") : "");
      o.fallback_zoom = a->fallback_zoom;
      const auto line = plan_polyline(a->plan);
      const auto tiles = maps::corridor_tiles(line, a->buffer_m, a->zoom);
      maps::MbtilesStore store(*out, maps::MbtilesStore::Mode::kReadWrite);
      if (ce90_given->count() > 0) maps::set_stated_accuracy(store, *ce90);
      std::vector<int> zooms;
      const int lowest = *min_zoom >= 0 ? *min_zoom : std::max(0, a->zoom - 4);
      for (int z = a->zoom; z >= lowest; --z) zooms.push_back(z);
      store.set_corridor({line, a->buffer_m, zooms});
      const bool tty = isatty(STDERR_FILENO) != 0;
      double last_plain = -1e9;
      o.on_progress = [tty, &last_plain](const tilefetch::FetchProgress& p) {
        if (tty) {
          std::fprintf(stderr, "\r%s   ", tilefetch::progress_line(p, true).c_str());
        } else if (p.elapsed_s - last_plain >= 5.0) {
          last_plain = p.elapsed_s;
          std::fprintf(stderr, "fetch: %s\n", tilefetch::progress_line(p, false).c_str());
        }
      };
      g_cancel = false;
      o.cancel = &g_cancel;
      std::signal(SIGINT, on_sigint);
      std::signal(SIGTERM, on_sigint);
      std::cout << "fetching " << tiles.size() << " tiles at zoom " << a->zoom << " from " << src.name << " into " << *out << "\n";
      const tilefetch::FetchReport r = tilefetch::fetch_tiles(store, src, tiles, o);
      std::signal(SIGINT, SIG_DFL);
      std::signal(SIGTERM, SIG_DFL);
      if (tty) std::fprintf(stderr, "\n");
      std::printf("stored %zu (+%zu fallback at zoom %d), already present %zu, no imagery %zu, failed %zu; %zu placeholders, %zu "
                  "invalid bodies, %zu retries, %zu rate-limited; %s in %.1f s\n",
                  r.stored, r.fallback_stored, a->fallback_zoom, r.already_present, r.no_imagery, r.failed, r.placeholders,
                  r.invalid_bodies, r.retries, r.rate_limited, mb(r.bytes).c_str(), r.wall_s);
      for (const auto& [why, n] : r.failure_reasons) std::printf("  failed: %zu x %s\n", n, why.c_str());
      if (r.flagged_coarse || r.flagged_stale || r.capture_date_unknown)
        std::printf("flags: %zu coarser than 0.5 m/px, %zu older than 2 years, %zu without a capture date\n", r.flagged_coarse,
                    r.flagged_stale, r.capture_date_unknown);
      if (r.cancelled) {
        std::cout << "interrupted: run the same command again to resume\n";
        return 130;
      }
      const size_t overviews = maps::build_overviews(store, a->zoom, lowest, "overview of " + src.name);
      maps::write_standard_metadata(store, fs::path(*out).stem().string(), src.attribution,
                                    "orthonav mission imagery for " + a->plan);
      std::cout << "overviews: " << overviews << " tiles down to zoom " << lowest << "\n";
      if (r.failed > 0) {
        std::cout << r.failed << " tiles failed: run the same command again to retry them, then `orthonav maps verify " << *out
                  << "`\n";
        return 3;
      }
      return 0;
    };
  });
}

void add_import(CLI::App* group, Action& action) {
  auto* cmd = group->add_subcommand("import", "tile a georeferenced orthophoto (any GDAL raster) into an MBTiles store");
  auto in = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto o = std::make_shared<maps::ImportOptions>();
  cmd->add_option("raster", *in, "GeoTIFF/VRT/...")->required()->check(CLI::ExistingFile);
  cmd->add_option("--out", *out, "the .mbtiles store (created or added to)")->required();
  cmd->add_option("--zoom", o->zoom, "zoom to tile at (default: the finest the raster supports)");
  cmd->add_option("--min-zoom", o->min_zoom, "overviews down to this zoom (default: zoom - 4)");
  cmd->add_option("--capture-date", o->capture_date, "survey date (YYYY-MM-DD) stored with every tile");
  auto ce90 = std::make_shared<double>(0.0);
  const CLI::Option* ce90_given = cmd->add_option(
      "--accuracy-ce90-m", *ce90,
      "the survey's stated horizontal accuracy, CE90 in metres (default: the raster's ORTHONAV_ACCURACY_CE90_M)");
  cmd->callback([&action, in, out, o, ce90, ce90_given] {
    action = [in, out, o, ce90, ce90_given] {
      maps::MbtilesStore store(*out, maps::MbtilesStore::Mode::kReadWrite);
      maps::ImportOptions opts = *o;
      if (ce90_given->count() > 0) opts.accuracy_ce90_m = *ce90;
      const bool tty = isatty(STDERR_FILENO) != 0;
      opts.on_progress = [tty](size_t done, size_t total) {
        std::fprintf(stderr, tty ? "\rimport: %zu/%zu tiles   " : "import: %zu/%zu tiles\n", done, total);
      };
      const maps::ImportReport r = maps::import_raster(*in, store, opts);
      if (tty) std::fprintf(stderr, "\n");
      maps::write_standard_metadata(store, fs::path(*out).stem().string(), "", "imported from " + *in);
      std::printf("imported %zu tiles at zoom %d (%.3f m/px) and %zu overview tiles into %s\n", r.tiles, r.zoom, r.gsd_m,
                  r.overview_tiles, out->c_str());
      return 0;
    };
  });
}

void add_verify(CLI::App* group, Action& action) {
  auto* cmd = group->add_subcommand("verify", "re-check every tile of a store and list the holes in its corridor");
  auto path = std::make_shared<std::string>();
  auto a = std::make_shared<CorridorArgs>();
  cmd->add_option("store", *path, ".mbtiles")->required()->check(CLI::ExistingFile);
  add_corridor_options(cmd, *a, false);
  cmd->callback([&action, path, a] {
    action = [path, a] {
      maps::MbtilesStore store(*path, maps::MbtilesStore::Mode::kReadOnly);
      size_t bad = 0, checked = 0;
      std::map<uint64_t, size_t> repeats;
      for (int z : store.zooms()) {
        for (const auto& t : store.tiles(z)) {
          const auto bytes = store.tile(t);
          const maps::TileCheck c = maps::check_tile_bytes(*bytes);
          ++checked;
          ++repeats[maps::fnv1a64(*bytes)];
          if (!c.ok()) {
            ++bad;
            std::printf("bad tile %d/%d/%d: %s (%s)\n", t.zoom, t.x, t.y, maps::to_string(c.verdict), c.detail.c_str());
          }
        }
      }
      size_t repeated = 0;
      for (const auto& [h, n] : repeats)
        if (n >= 3) repeated += n;
      // Holes: corridor tiles at the preferred zoom with neither their own tile nor a fallback parent.
      std::vector<geo::LatLon> line;
      double buffer = a->buffer_m;
      int zoom = a->zoom;
      if (!a->plan.empty()) {
        line = plan_polyline(a->plan);
      } else if (const auto c = store.corridor()) {
        line = c->polyline;
        buffer = c->buffer_m;
        if (!c->zooms.empty()) zoom = c->zooms.front();
      }
      size_t holes = 0, fallback_used = 0, corridor = 0;
      if (!line.empty()) {
        for (const auto& t : maps::corridor_tiles(line, buffer, zoom)) {
          ++corridor;
          if (store.has_tile(t)) continue;
          const int fallback = a->fallback_zoom >= zoom ? zoom - 1 : a->fallback_zoom;
          const int shift = fallback >= 0 ? zoom - fallback : 0;
          if (shift > 0 && store.has_tile({t.x >> shift, t.y >> shift, fallback})) {
            ++fallback_used;
            continue;
          }
          if (holes++ < 20) {
            const geo::LatLon c = geo::tile_nw_corner(t.x, t.y, t.zoom);
            std::printf("hole %d/%d/%d near %.6f,%.6f\n", t.zoom, t.x, t.y, c.lat_deg, c.lon_deg);
          }
        }
      }
      const auto flags = store.count_by("validation");
      size_t coarse = 0, stale = 0;
      for (const auto& [v, n] : flags) {
        if (v.find("coarse") != std::string::npos) coarse += n;
        if (v.find("stale") != std::string::npos) stale += n;
      }
      const auto dates = store.count_by("capture_date");
      const size_t unknown = dates.count("unknown") ? dates.at("unknown") : 0;
      std::printf("%zu tiles checked, %zu bad, %zu with content repeated 3+ times\n", checked, bad, repeated);
      if (corridor)
        std::printf("corridor: %zu tiles at zoom %d, %zu covered by the fallback zoom, %zu holes\n", corridor, zoom, fallback_used,
                    holes);
      else std::printf("corridor: none stored and no --plan given: holes not checked\n");
      std::printf("flags: %zu coarser than 0.5 m/px, %zu older than 2 years, %zu without a capture date\n", coarse, stale, unknown);
      const bool ok = bad == 0 && holes == 0 && repeated == 0;
      std::printf("%s\n", ok ? "verify: OK" : "verify: FAILED");
      return ok ? 0 : 1;
    };
  });
}

void add_info(CLI::App* group, Action& action) {
  auto* cmd = group->add_subcommand("info", "print a store's metadata, zooms, resolution and provenance");
  auto path = std::make_shared<std::string>();
  cmd->add_option("store", *path, ".mbtiles")->required()->check(CLI::ExistingFile);
  cmd->callback([&action, path] {
    action = [path] {
      maps::MbtilesStore store(*path, maps::MbtilesStore::Mode::kReadOnly);
      for (const auto& [k, v] : store.all_metadata())
        if (k != "orthonav:corridor") std::printf("%-12s %s\n", k.c_str(), v.c_str());
      if (const auto c = store.corridor())
        std::printf("corridor     %zu points, +/- %.0f m\n", c->polyline.size(), c->buffer_m);
      for (int z : store.zooms()) {
        const cv::Rect r = *store.tile_range(z);
        const double lat = geo::tile_nw_corner(r.x, r.y + r.height / 2, z).lat_deg;
        std::printf("zoom %2d: %7zu tiles, %10s, %.3f m/px\n", z, store.tile_count(z), mb(static_cast<double>(store.tile_bytes(z))).c_str(),
                    geo::ground_resolution_mpp(lat, z));
      }
      for (const char* col : {"source", "capture_date", "validation"})
        for (const auto& [v, n] : store.count_by(col)) std::printf("%-12s %7zu x %s\n", col, n, v.c_str());
      return 0;
    };
  });
}

}  // namespace

void add_maps(CLI::App& app, Action& action) {
  auto* group = app.add_subcommand("maps", "mission imagery: plan, fetch, import, verify, info");
  group->require_subcommand(1);
  add_plan(group, action);
  add_fetch(group, action);
  add_import(group, action);
  add_verify(group, action);
  add_info(group, action);
}

}  // namespace orthonav::app
