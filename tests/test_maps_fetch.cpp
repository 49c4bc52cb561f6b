// The tile download against a tile server on loopback that serves tiles of the bundled orthophoto
// and misbehaves like real ones: 404, 500, 429 with Retry-After, slow and stalled responses,
// truncated JPEGs, HTML error pages with status 200, placeholder tiles, dropped connections, a
// session POST and a wrong key. Also: `orthonav maps fetch` killed with SIGKILL resumes, and
// `orthonav maps verify` passes on the result.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>

#include <atomic>
#include <iomanip>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <thread>

#include "maps/flight_plan.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tile_check.hpp"
#include "maps/tile_import.hpp"
#include "maps/tiled_map.hpp"
#include "tilefetch/tile_fetcher.hpp"
#include "maps_test_support.hpp"
#include "temp_dir_support.hpp"

// Last: it pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace fs = std::filesystem;
using namespace orthonav;
using Clock = std::chrono::steady_clock;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_maps_fetch");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

fs::path temp_dir(const std::string& name) {
  const fs::path d = kTempRoot / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// What the server holds: the bundled orthophoto as z18 tiles with a z17 level (and below).
const std::string& origin_store() {
  static const std::string path = maps::mtest::cached_ftan_store(15);
  return path;
}

enum class Fault { kNone, k404, k500Once, k429Once, kSlow, kStallOnce, kTruncatedOnce, kHtmlOnce, kPlaceholder, kDropOnce, k403 };

class TileServer {
 public:
  using Rule = std::function<Fault(const geo::TileXY&)>;
  explicit TileServer(Rule rule, std::string required_header = "") : rule_(std::move(rule)), required_(std::move(required_header)) {
    store_ = std::make_unique<maps::MbtilesStore>(origin_store(), maps::MbtilesStore::Mode::kReadOnly);
    cv::Mat ph(256, 256, CV_8UC3, cv::Scalar(190, 190, 190));
    cv::putText(ph, "no imagery", {20, 128}, cv::FONT_HERSHEY_SIMPLEX, 1.0, cv::Scalar(90, 90, 90), 2);
    cv::imencode(".jpg", ph, placeholder_);
    srv_.Post("/session", [this](const httplib::Request& req, httplib::Response& res) {
      if (req.get_param_value("key") != "K123") {
        res.status = 403;
        res.set_content(R"({"error": "bad key"})", "application/json");
        return;
      }
      res.set_content(R"({"session": "S-42", "expiry": "1999999999"})", "application/json");
    });
    srv_.Get(R"(/tiles/(\d+)/(\d+)/(\d+)\.jpg)", [this](const httplib::Request& req, httplib::Response& res) { serve(req, res); });
    port_ = srv_.bind_to_any_port("127.0.0.1");
    thread_ = std::thread([this] { srv_.listen_after_bind(); });
    while (!srv_.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ~TileServer() {
    srv_.stop();
    thread_.join();
  }
  int port() const { return port_; }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_) + "/tiles/{z}/{x}/{y}.jpg"; }
  size_t requests(const geo::TileXY& t) {
    std::lock_guard lock(mutex_);
    return count_[key(t)];
  }
  size_t total_requests() {
    std::lock_guard lock(mutex_);
    return total_;
  }
  std::vector<Clock::time_point> times(const geo::TileXY& t) {
    std::lock_guard lock(mutex_);
    return times_[key(t)];
  }
  std::string last_user_agent() {
    std::lock_guard lock(mutex_);
    return user_agent_;
  }
  double delay_s = 0.0;  // for every tile (the resume test)

 private:
  static std::string key(const geo::TileXY& t) { return std::to_string(t.zoom) + "/" + std::to_string(t.x) + "/" + std::to_string(t.y); }

  void serve(const httplib::Request& req, httplib::Response& res) {
    const geo::TileXY t{std::stoi(req.matches[2]), std::stoi(req.matches[3]), std::stoi(req.matches[1])};
    size_t n;
    {
      std::lock_guard lock(mutex_);
      n = ++count_[key(t)];
      ++total_;
      times_[key(t)].push_back(Clock::now());
      user_agent_ = req.get_header_value("User-Agent");
    }
    if (!required_.empty() && req.get_header_value("X-Session") != required_) {
      res.status = 401;
      return;
    }
    if (delay_s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(delay_s));
    const Fault f = rule_(t);
    const auto bytes = store_->tile(t);
    if (f == Fault::k404 || !bytes) {
      res.status = 404;
      res.set_content("not found", "text/plain");
      return;
    }
    const bool first = n == 1;
    switch (f) {
      case Fault::k403: res.status = 403; return;
      case Fault::k500Once:
        if (first) { res.status = 500; return; }
        break;
      case Fault::k429Once:
        if (first) {
          res.status = 429;
          res.set_header("Retry-After", "1");
          return;
        }
        break;
      case Fault::kSlow: std::this_thread::sleep_for(std::chrono::milliseconds(300)); break;
      case Fault::kStallOnce:
        if (first) {
          // Headers, then silence: the client's stall timeout must drop it.
          res.set_chunked_content_provider("image/jpeg", [](size_t, httplib::DataSink& sink) {
            std::this_thread::sleep_for(std::chrono::milliseconds(2500));
            sink.done();
            return true;
          });
          return;
        }
        break;
      case Fault::kTruncatedOnce:
        if (first) {
          res.set_content(std::string(bytes->begin(), bytes->begin() + static_cast<long>(bytes->size() / 2)), "image/jpeg");
          return;
        }
        break;
      case Fault::kHtmlOnce:
        if (first) {
          res.set_content("<html><body><h1>Service temporarily unavailable</h1></body></html>", "text/html");
          return;
        }
        break;
      case Fault::kPlaceholder:
        res.set_content(std::string(placeholder_.begin(), placeholder_.end()), "image/jpeg");
        return;
      case Fault::kDropOnce:
        if (first) {
          res.set_content_provider(bytes->size(), "image/jpeg", [](size_t, size_t, httplib::DataSink&) { return false; });
          return;
        }
        break;
      default: break;
    }
    res.set_header("X-Capture-Date", "2021-07-01");
    res.set_content(std::string(bytes->begin(), bytes->end()), "image/jpeg");
  }

  Rule rule_;
  std::string required_;
  std::unique_ptr<maps::MbtilesStore> store_;
  std::vector<uint8_t> placeholder_;
  httplib::Server srv_;
  std::thread thread_;
  int port_ = 0;
  std::mutex mutex_;
  std::map<std::string, size_t> count_;
  std::map<std::string, std::vector<Clock::time_point>> times_;
  size_t total_ = 0;
  std::string user_agent_;
};

// A short route across the middle of the orthophoto.
std::vector<geo::LatLon> route() {
  maps::MbtilesStore s(origin_store(), maps::MbtilesStore::Mode::kReadOnly);
  const cv::Rect r = *s.tile_range(18);
  const geo::LatLon c = geo::tile_nw_corner(r.x + r.width / 2, r.y + r.height / 2, 18);
  return {geo::destination(c, 270, 300), geo::destination(c, 90, 300)};
}

tilefetch::TileSource source_for(const TileServer& s) {
  tilefetch::TileSource src;
  src.name = "loopback";
  src.url_template = s.url();
  src.requests_per_s = 200;
  src.max_connections = 4;
  src.capture_date_header = "X-Capture-Date";
  src.attribution = "test imagery";
  return src;
}

tilefetch::FetchOptions fast_options() {
  tilefetch::FetchOptions o;
  o.fallback_zoom = 17;
  o.stall_s = 1.0;
  o.timeout_s = 10.0;
  o.backoff_base_s = 0.05;
  o.backoff_max_s = 0.5;
  return o;
}

int run_cli(const std::vector<std::string>& args, std::string* output = nullptr, pid_t* pid_out = nullptr, bool wait = true) {
  fs::create_directories(kTempRoot);
  const fs::path log = kTempRoot / "cli.log";
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    std::vector<char*> argv{const_cast<char*>(ORTHONAV_CLI)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(ORTHONAV_CLI, argv.data());
    _exit(127);
  }
  if (pid_out) *pid_out = pid;
  if (!wait) return 0;
  int status = 0;
  waitpid(pid, &status, 0);
  if (output) {
    std::ifstream in(log);
    *output = std::string(std::istreambuf_iterator<char>(in), {});
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

TEST(TileFetch, CompletesThroughEveryKindOfServerFault) {
  const auto line = route();
  const auto tiles = maps::corridor_tiles(line, 200.0, 18);
  ASSERT_GE(tiles.size(), 16u);
  // Faults by tile, deterministic: each kind on a few tiles; a 2x2 block of placeholders and a
  // column of 404s that the z17 fallback must fill.
  std::map<std::pair<int, int>, Fault> faults;
  const Fault kinds[] = {Fault::k500Once, Fault::k429Once, Fault::kSlow, Fault::kStallOnce, Fault::kTruncatedOnce, Fault::kHtmlOnce,
                         Fault::kDropOnce};
  for (size_t i = 0; i < tiles.size(); ++i) faults[{tiles[i].x, tiles[i].y}] = i % 2 ? kinds[(i / 2) % 7] : Fault::kNone;
  const int x0 = tiles.front().x;
  for (const auto& t : tiles) {
    if (t.x == x0) faults[{t.x, t.y}] = Fault::k404;
    if (t.x == x0 + 2 || t.x == x0 + 3) faults[{t.x, t.y}] = (t.y % 2 == 0) ? Fault::kPlaceholder : faults[{t.x, t.y}];
  }
  TileServer server([&](const geo::TileXY& t) {
    if (t.zoom != 18) return Fault::kNone;
    const auto it = faults.find({t.x, t.y});
    return it == faults.end() ? Fault::kNone : it->second;
  });
  const fs::path d = temp_dir("faults");
  maps::MbtilesStore store((d / "m.mbtiles").string(), maps::MbtilesStore::Mode::kReadWrite);
  auto o = fast_options();
  std::vector<tilefetch::FetchProgress> progress;
  o.on_progress = [&](const tilefetch::FetchProgress& p) { progress.push_back(p); };
  o.progress_interval_s = 0.1;
  const auto r = tilefetch::fetch_tiles(store, source_for(server), tiles, o);

  size_t expect_stored = 0, expect_missing = 0;
  for (const auto& t : tiles) {
    const Fault f = faults[{t.x, t.y}];
    if (f == Fault::k404 || f == Fault::kPlaceholder) {
      ++expect_missing;
      EXPECT_FALSE(store.has_tile(t));
      EXPECT_TRUE(store.is_known(t)) << "recorded as a miss, so a resume does not ask again";
      EXPECT_TRUE(store.has_tile({t.x >> 1, t.y >> 1, 17})) << "its z17 parent stands in";
    } else {
      ++expect_stored;
      ASSERT_TRUE(store.has_tile(t)) << "tile " << t.x << "," << t.y << " fault " << static_cast<int>(f);
      const auto bytes = *store.tile(t);
      EXPECT_TRUE(maps::check_tile_bytes(bytes).ok());
      maps::MbtilesStore origin(origin_store(), maps::MbtilesStore::Mode::kReadOnly);
      EXPECT_EQ(bytes, *origin.tile(t)) << "the stored tile is the one served, complete";
    }
  }
  EXPECT_EQ(r.stored, expect_stored);
  EXPECT_EQ(r.failed, 0u);
  EXPECT_GE(r.fallback_stored, 2u);
  EXPECT_GE(r.placeholders, 3u);
  EXPECT_GE(r.rate_limited, 1u);
  EXPECT_GE(r.invalid_bodies, 2u);  // truncated + HTML
  EXPECT_GE(r.retries, 6u);
  EXPECT_EQ(r.capture_date_unknown, 0u);
  // Retry-After: 1 was honoured for the tile that got it.
  for (const auto& t : tiles)
    if (faults[{t.x, t.y}] == Fault::k429Once) {
      const auto ts = server.times(t);
      ASSERT_GE(ts.size(), 2u);
      EXPECT_GE(std::chrono::duration<double>(ts[1] - ts[0]).count(), 0.95);
    }
  // Every other fault costs at most a few requests.
  for (const auto& t : tiles) EXPECT_LE(server.requests(t), 3u);
  EXPECT_NE(server.last_user_agent().find("orthonav/"), std::string::npos);
  // Provenance per tile.
  const auto prov = store.provenance(tiles[0].x == x0 ? tiles.back() : tiles[0]);
  ASSERT_TRUE(prov.has_value());
  EXPECT_EQ(prov->capture_date, "2021-07-01");
  EXPECT_EQ(prov->source, "loopback");
  ASSERT_FALSE(progress.empty());
  EXPECT_LE(progress.back().done, progress.back().total);
  EXPECT_GE(progress.back().total, tiles.size());
  const std::string bar = tilefetch::progress_line(progress.back(), true);
  EXPECT_EQ(bar.front(), '[');
  EXPECT_NE(bar.find("tiles/s"), std::string::npos);
  EXPECT_NE(bar.find("ETA"), std::string::npos);
  EXPECT_EQ(*store.metadata("attribution"), "test imagery");

  // A second run asks the server for nothing.
  const size_t before = server.total_requests();
  const auto again = tilefetch::fetch_tiles(store, source_for(server), tiles, o);
  EXPECT_EQ(server.total_requests(), before);
  EXPECT_EQ(again.stored, 0u);
  EXPECT_EQ(again.already_present, tiles.size());
}

TEST(TileFetch, RequestRateLimitHolds) {
  const auto tiles = maps::corridor_tiles(route(), 100.0, 18);
  TileServer server([](const geo::TileXY&) { return Fault::kNone; });
  const fs::path d = temp_dir("rate");
  maps::MbtilesStore store((d / "m.mbtiles").string(), maps::MbtilesStore::Mode::kReadWrite);
  auto src = source_for(server);
  src.requests_per_s = 20;
  const auto t0 = Clock::now();
  const auto r = tilefetch::fetch_tiles(store, src, tiles, fast_options());
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_EQ(r.stored, tiles.size());
  // n requests at 20/s, the first one free: (n - 1) / 20 s at least.
  EXPECT_GE(s, (static_cast<double>(tiles.size()) - 1.5) / 20.0);
}

TEST(TileFetch, SessionIsCreatedFirstAndAWrongKeyStopsTheDownload) {
  const auto tiles = maps::corridor_tiles(route(), 100.0, 18);
  TileServer server([](const geo::TileXY&) { return Fault::kNone; }, "S-42");
  const fs::path d = temp_dir("session");
  auto src = source_for(server);
  src.has_session = true;
  src.session.url = "http://127.0.0.1:" + std::to_string(server.port()) + "/session?key={key}";
  src.session.body = R"({"mapType": "satellite"})";
  src.headers["X-Session"] = "{session}";
  src.needs_key = true;
  auto o = fast_options();
  {
    maps::MbtilesStore store((d / "m.mbtiles").string(), maps::MbtilesStore::Mode::kReadWrite);
    EXPECT_THROW(tilefetch::fetch_tiles(store, src, tiles, o), tilefetch::FetchError) << "no key given";
    o.key = "wrong";
    try {
      tilefetch::fetch_tiles(store, src, tiles, o);
      FAIL() << "a refused session must stop the download";
    } catch (const tilefetch::FetchError& e) {
      EXPECT_NE(std::string(e.what()).find("403"), std::string::npos) << e.what();
    }
    o.key = "K123";
    const auto r = tilefetch::fetch_tiles(store, src, tiles, o);
    EXPECT_EQ(r.stored, tiles.size());
  }
  // Every tile refused (a key without imagery rights): a clear error, not a store of holes.
  TileServer refusing([](const geo::TileXY&) { return Fault::k403; });
  maps::MbtilesStore store2((d / "m2.mbtiles").string(), maps::MbtilesStore::Mode::kReadWrite);
  EXPECT_THROW(tilefetch::fetch_tiles(store2, source_for(refusing), tiles, fast_options()), tilefetch::FetchError);
}

TEST(TileFetch, ProfilesAndTemplates) {
  const std::string profiles = std::string(ORTHONAV_SOURCE_DIR) + "/data/tile_sources.yaml";
  const auto g = tilefetch::resolve_source("google-satellite", profiles);
  EXPECT_TRUE(g.has_session);
  EXPECT_TRUE(g.needs_key);
  const auto b = tilefetch::resolve_source("bing-aerial", profiles);
  const geo::TileXY t{8619, 5859, 14};
  EXPECT_EQ(tilefetch::expand(b.url_template, b, t, "", ""),
            "https://ecn.t" + b.subdomains[(t.x + t.y) % 4] + ".tiles.virtualearth.net/tiles/a" + geo::quadkey(t) + ".jpeg?g=1");
  const auto e = tilefetch::resolve_source("esri-world-imagery", profiles);
  EXPECT_EQ(tilefetch::expand(e.url_template, e, t, "", ""),
            "https://server.arcgisonline.com/ArcGIS/rest/services/World_Imagery/MapServer/tile/14/5859/8619");
  const auto c = tilefetch::resolve_source("https://{s}.example.com/{z}/{x}/{y}.jpg?k={key}", profiles);
  EXPECT_TRUE(c.needs_key);
  EXPECT_EQ(tilefetch::expand(c.url_template, c, {1, 2, 3}, "abc", ""), "https://a.example.com/3/1/2.jpg?k=abc");
  try {
    tilefetch::resolve_source("no-such-service", profiles);
    FAIL();
  } catch (const tilefetch::FetchError& err) {
    EXPECT_NE(std::string(err.what()).find("esri-world-imagery"), std::string::npos) << "lists the known profiles";
  }
}

TEST(TileFetchCli, KilledWithSigkillResumesAndVerifies) {
  TileServer server([](const geo::TileXY&) { return Fault::kNone; });
  server.delay_s = 0.03;
  const fs::path d = temp_dir("kill");
  const auto line = route();
  {
    std::ofstream plan(d / "plan.csv");
    plan << "lat_deg,lon_deg\n";
    for (const auto& p : line) plan << std::setprecision(10) << p.lat_deg << "," << p.lon_deg << "\n";
  }
  const std::string store = (d / "mission.mbtiles").string();
  const std::vector<std::string> args{"maps", "fetch", "--plan", (d / "plan.csv").string(), "--source", server.url(), "--out", store,
                                      "--zoom", "18", "--fallback-zoom", "17", "--buffer-m", "400", "--rate", "100",
                                      "--connections", "2", "--min-zoom", "16", "--accuracy-ce90-m", "5"};
  const size_t planned = maps::corridor_tiles(line, 400.0, 18).size();
  ASSERT_GT(planned, 40u);
  pid_t pid = 0;
  run_cli(args, nullptr, &pid, false);
  // Wait until part of the corridor is stored, then kill -9 mid-download.
  size_t stored = 0;
  for (int i = 0; i < 400 && stored < planned / 3; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
    if (!fs::exists(store)) continue;
    try {
      maps::MbtilesStore s(store, maps::MbtilesStore::Mode::kReadOnly);
      stored = s.tile_count(18);
    } catch (const maps::MapError&) {
    }
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the fetch finished before it could be killed";
  size_t after_kill = 0;
  {
    maps::MbtilesStore s(store, maps::MbtilesStore::Mode::kReadOnly);
    after_kill = s.tile_count(18);
    EXPECT_LT(after_kill, planned);
    for (const auto& t : s.tiles(18)) EXPECT_TRUE(maps::check_tile_bytes(*s.tile(t)).ok()) << "nothing half-written is kept";
  }
  const size_t requests_before = server.total_requests();
  std::string out;
  ASSERT_EQ(run_cli(args, &out), 0) << out;
  EXPECT_NE(out.find("already present " + std::to_string(after_kill)), std::string::npos) << out;
  EXPECT_LE(server.total_requests() - requests_before, planned - after_kill + 8) << "stored tiles are not fetched again";
  ASSERT_EQ(run_cli({"maps", "verify", store}, &out), 0) << out;
  EXPECT_NE(out.find("verify: OK"), std::string::npos) << out;
  EXPECT_NE(out.find("0 holes"), std::string::npos) << out;
  ASSERT_EQ(run_cli({"maps", "info", store}, &out), 0) << out;
  EXPECT_NE(out.find("zoom 16"), std::string::npos) << out;
  EXPECT_NE(out.find("orthonav:accuracy_ce90_m 5.000"), std::string::npos) << out;  // the provider's stated accuracy
  EXPECT_EQ(maps::open_tiled_map(store)->stated_accuracy_ce90_m(), 5.0);
  // A store with a hole in its corridor fails verification.
  {
    maps::MbtilesStore s(store, maps::MbtilesStore::Mode::kReadWrite);
    const auto t = s.tiles(18).front();
    s.remove_tile(t);
    s.remove_tile({t.x >> 1, t.y >> 1, 17});
  }
  EXPECT_EQ(run_cli({"maps", "verify", store}, &out), 1) << out;
  EXPECT_NE(out.find("1 holes"), std::string::npos) << out;
}

TEST(TileFetchCli, PlanPrintsTheCorridor) {
  const fs::path d = temp_dir("plancli");
  {
    std::ofstream plan(d / "plan.csv");
    plan << "46.80,10.20\n46.80,10.33\n";
  }
  std::string out;
  ASSERT_EQ(run_cli({"maps", "plan", "--plan", (d / "plan.csv").string(), "--buffer-m", "2000"}, &out), 0) << out;
  EXPECT_NE(out.find("route 9.9 km"), std::string::npos) << out;
  EXPECT_NE(out.find("meets M2"), std::string::npos) << out;
  EXPECT_NE(run_cli({"maps", "plan", "--plan", (d / "missing.csv").string()}, &out), 0);
}

TEST(TileFetchCli, RunPreloadsTheStoresCorridorAndReportsTheMap) {
  // A store with a corridor, as `maps fetch` leaves it: the live service preloads it before flying.
  const fs::path d = temp_dir("run");
  const std::string store = (d / "mission.mbtiles").string();
  fs::copy_file(origin_store(), store);
  const auto line = route();
  {
    maps::MbtilesStore s(store, maps::MbtilesStore::Mode::kReadWrite);
    s.set_corridor({line, 300.0, {18, 17}});
  }
  std::string out;
  const int port = 15000 + ::getpid() % 1000;
  ASSERT_EQ(run_cli({"run", "--fc", "udp://127.0.0.1:" + std::to_string(port), "--map", store, "--preload-min-gsd-m", "0.3",
                     "--duration-s", "1.5", "--status-every-s", "1"},
                    &out),
            0)
      << out;
  size_t expected = 0;  // --preload-min-gsd-m 0.3: every zoom of the store, 18 down to 15
  for (int z = 18; z >= 15; --z) expected += maps::corridor_tiles(line, 300.0, z).size();
  EXPECT_NE(out.find("corridor +/- 300 m preloaded, " + std::to_string(expected) + " tiles"), std::string::npos) << out;
  EXPECT_NE(out.find("\"preloaded_tiles\":" + std::to_string(expected)), std::string::npos) << out;
  EXPECT_NE(out.find("\"disk_reads_after_preload\":0"), std::string::npos) << out;
}
