#include "tilefetch/tile_fetcher.hpp"

#include <curl/curl.h>
#include <spdlog/spdlog.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <deque>
#include <memory>
#include <random>
#include <set>
#include <thread>

#include "maps/tile_check.hpp"
#include "maps/tile_import.hpp"

namespace orthonav::tilefetch {

namespace {

using Clock = std::chrono::steady_clock;
constexpr size_t kMaxBodyBytes = size_t{8} << 20;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

struct CurlGlobal {
  CurlGlobal() { curl_global_init(CURL_GLOBAL_DEFAULT); }
};
void ensure_curl() { static CurlGlobal g; }

struct Job {
  geo::TileXY tile;
  bool fallback = false;  // a coarser tile standing in for preferred ones
  int attempts = 0;
  Clock::time_point not_before{};
  // per request
  std::vector<uint8_t> body;
  std::string retry_after, capture_date, content_type;
  curl_slist* headers = nullptr;
  CURL* easy = nullptr;
};

size_t on_body(char* ptr, size_t size, size_t n, void* user) {
  auto* job = static_cast<Job*>(user);
  if (job->body.size() + size * n > kMaxBodyBytes) return 0;  // not a tile: abort the transfer
  job->body.insert(job->body.end(), ptr, ptr + size * n);
  return size * n;
}

struct HeaderCtx {
  Job* job;
  const std::string* capture_header;
};

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\r' || s.back() == '\n' || s.back() == ' ')) s.pop_back();
  const auto f = s.find_first_not_of(' ');
  return f == std::string::npos ? "" : s.substr(f);
}

bool header_is(const std::string& line, const std::string& name) {
  if (line.size() <= name.size() || line[name.size()] != ':') return false;
  for (size_t i = 0; i < name.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(line[i])) != std::tolower(static_cast<unsigned char>(name[i]))) return false;
  return true;
}

size_t on_header(char* ptr, size_t size, size_t n, void* user) {
  auto* ctx = static_cast<HeaderCtx*>(user);
  const std::string line(ptr, size * n);
  if (header_is(line, "Retry-After")) ctx->job->retry_after = trim(line.substr(12));
  if (header_is(line, "Content-Type")) ctx->job->content_type = trim(line.substr(13));
  if (!ctx->capture_header->empty() && header_is(line, *ctx->capture_header))
    ctx->job->capture_date = trim(line.substr(ctx->capture_header->size() + 1));
  return size * n;
}

// Retry-After is either seconds or an HTTP date.
double retry_after_s(const std::string& v) {
  if (v.empty()) return -1.0;
  char* end = nullptr;
  const double s = std::strtod(v.c_str(), &end);
  if (end && *end == '\0' && s >= 0) return s;
  const time_t when = curl_getdate(v.c_str(), nullptr);
  if (when < 0) return -1.0;
  return std::max(0.0, static_cast<double>(when - std::time(nullptr)));
}

// "YYYY-MM-DD..." -> years before now; NaN when not a date.
double age_years(const std::string& date) {
  int y = 0, m = 0, d = 0;
  if (std::sscanf(date.c_str(), "%4d-%2d-%2d", &y, &m, &d) != 3 || m < 1 || m > 12 || d < 1 || d > 31) return std::nan("");
  std::tm tm{};
  tm.tm_year = y - 1900, tm.tm_mon = m - 1, tm.tm_mday = d;
  const time_t t = timegm(&tm);
  return static_cast<double>(std::time(nullptr) - t) / (365.25 * 86400.0);
}

std::string http_post_session(const TileSource& src, const std::string& key, const std::string& user_agent) {
  auto sub = [&](std::string s) {
    for (size_t p = s.find("{key}"); p != std::string::npos; p = s.find("{key}", p + key.size())) s.replace(p, 5, key);
    return s;
  };
  const std::string url = sub(src.session.url), body = sub(src.session.body);
  CURL* c = curl_easy_init();
  std::vector<uint8_t> reply;
  Job j;
  curl_slist* h = curl_slist_append(nullptr, ("Content-Type: " + src.session.content_type).c_str());
  curl_easy_setopt(c, CURLOPT_URL, url.c_str());
  curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
  curl_easy_setopt(c, CURLOPT_USERAGENT, user_agent.c_str());
  curl_easy_setopt(c, CURLOPT_TIMEOUT, 30L);
  curl_easy_setopt(c, CURLOPT_NOSIGNAL, 1L);
  if (src.session.method == "POST") curl_easy_setopt(c, CURLOPT_COPYPOSTFIELDS, body.c_str());
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_body);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, &j);
  const CURLcode rc = curl_easy_perform(c);
  long code = 0;
  curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &code);
  curl_slist_free_all(h);
  curl_easy_cleanup(c);
  const std::string text(j.body.begin(), j.body.end());
  if (rc != CURLE_OK) throw FetchError("tile source '" + src.name + "': session request failed (" + curl_easy_strerror(rc) + ")");
  if (code != 200)
    throw FetchError("tile source '" + src.name + "': session request answered HTTP " + std::to_string(code) +
                     (code == 401 || code == 403 ? " (check the API key)" : "") + ": " + text.substr(0, 200));
  try {
    const auto js = nlohmann::json::parse(text);
    return js.at(src.session.token_field).get<std::string>();
  } catch (const nlohmann::json::exception&) {
    throw FetchError("tile source '" + src.name + "': session reply has no '" + src.session.token_field + "' field: " +
                     text.substr(0, 200));
  }
}

}  // namespace

std::string progress_line(const FetchProgress& p, bool bar) {
  char eta[32];
  const int e = static_cast<int>(std::lround(std::max(0.0, p.eta_s)));
  if (e >= 3600) std::snprintf(eta, sizeof eta, "%dh%02dm", e / 3600, (e / 60) % 60);
  else std::snprintf(eta, sizeof eta, "%dm%02ds", e / 60, e % 60);
  const double mbps = p.elapsed_s > 0 ? p.bytes / p.elapsed_s / 1e6 : 0.0;
  char tail[160];
  std::snprintf(tail, sizeof tail, "%zu/%zu tiles (%zu failed)  %.1f tiles/s  %.2f MB/s  ETA %s", p.done, p.total, p.failed,
                p.tiles_per_s, mbps, eta);
  if (!bar) return tail;
  constexpr int kWidth = 30;
  const int filled = p.total ? static_cast<int>(kWidth * static_cast<double>(p.done) / static_cast<double>(p.total)) : kWidth;
  return "[" + std::string(static_cast<size_t>(filled), '#') + std::string(static_cast<size_t>(kWidth - filled), '-') + "] " + tail;
}

FetchReport fetch_tiles(maps::MbtilesStore& store, const TileSource& src, const std::vector<geo::TileXY>& tiles,
                        const FetchOptions& o) {
  ensure_curl();
  const auto t0 = Clock::now();
  FetchReport report;
  report.planned = tiles.size();
  if (src.needs_key && o.key.empty())
    throw FetchError("tile source '" + src.name + "' needs an API key: give --key (or ORTHONAV_TILE_KEY)");
  const std::string ua = o.user_agent.empty()
                             ? std::string("orthonav/") + ORTHONAV_VERSION + " (UAV imagery pre-fetch; libcurl)"
                             : o.user_agent;
  const std::string session = src.has_session ? http_post_session(src, o.key, ua) : "";

  maps::PlaceholderDetector placeholders(o.placeholder_threshold);
  for (const auto& h : store.placeholder_hashes()) {
    if (!h.empty()) placeholders.seed(std::stoull(h, nullptr, 16));
  }

  // The work list: preferred tiles not yet known to the store, and the fallback parents of those
  // that turn out to have no imagery.
  std::deque<std::unique_ptr<Job>> queue;
  std::set<std::pair<int, int>> fallback_queued;
  const bool use_fallback = o.fallback_zoom >= 0 && !tiles.empty() && o.fallback_zoom < tiles.front().zoom;
  auto queue_fallback = [&](const geo::TileXY& t) {
    if (!use_fallback) return false;
    const int shift = t.zoom - o.fallback_zoom;
    const geo::TileXY parent{t.x >> shift, t.y >> shift, o.fallback_zoom};
    if (!fallback_queued.insert({parent.x, parent.y}).second) return true;
    if (store.is_known(parent)) return true;
    auto j = std::make_unique<Job>();
    j->tile = parent;
    j->fallback = true;
    queue.push_back(std::move(j));
    ++report.planned;
    return true;
  };
  for (const auto& t : tiles) {
    if (store.has_tile(t)) {
      ++report.already_present;
      continue;
    }
    if (store.is_known(t)) {  // a recorded miss: its stand-in may still be missing
      ++report.already_present;
      queue_fallback(t);
      continue;
    }
    auto j = std::make_unique<Job>();
    j->tile = t;
    queue.push_back(std::move(j));
  }

  CURLM* multi = curl_multi_init();
  curl_multi_setopt(multi, CURLMOPT_MAX_HOST_CONNECTIONS, static_cast<long>(src.max_connections));
  curl_multi_setopt(multi, CURLMOPT_MAX_TOTAL_CONNECTIONS, static_cast<long>(std::max(src.max_connections, 1) * 2));
  std::vector<std::unique_ptr<Job>> active;
  std::vector<std::unique_ptr<HeaderCtx>> header_ctx;
  std::mt19937 rng(std::random_device{}());
  std::uniform_real_distribution<double> jitter(0.5, 1.5);
  double tokens = 1.0;
  auto last_refill = Clock::now();
  Clock::time_point host_paused_until{};
  size_t done = 0, auth_failures = 0, successes = 0;
  auto last_progress = Clock::now();
  const int parallel = std::max(1, std::min(o.max_parallel, src.max_connections * 2));
  std::unique_ptr<maps::MbtilesStore::Batch> batch = std::make_unique<maps::MbtilesStore::Batch>(store);
  auto last_commit = Clock::now();
  const std::string now_iso = maps::utc_now_iso8601();

  auto finish = [&](std::unique_ptr<Job> j, bool failed, const std::string& reason) {
    ++done;
    if (failed) {
      ++report.failed;
      ++report.failure_reasons[reason];
      spdlog::debug("tile {}/{}/{}: {}", j->tile.zoom, j->tile.x, j->tile.y, reason);
    }
  };
  auto retry = [&](std::unique_ptr<Job> j, double delay_s, const std::string& reason) {
    if (j->attempts >= o.max_attempts) {
      finish(std::move(j), true, reason + " (gave up after " + std::to_string(o.max_attempts) + " attempts)");
      return;
    }
    ++report.retries;
    j->not_before = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(delay_s));
    queue.push_back(std::move(j));
  };
  auto backoff = [&](int attempts) {
    return std::min(o.backoff_max_s, o.backoff_base_s * std::ldexp(1.0, std::max(0, attempts - 1))) * jitter(rng);
  };
  auto no_imagery = [&](std::unique_ptr<Job> j, const std::string& why, const std::string& hash) {
    store.record_miss(j->tile, {src.name, now_iso, "unknown", why, hash});
    if (j->fallback || !queue_fallback(j->tile)) ++report.no_imagery;
    finish(std::move(j), false, "");
  };

  while (!queue.empty() || !active.empty()) {
    if (o.cancel && o.cancel->load()) {
      report.cancelled = true;
      break;
    }
    // Refill the request-rate bucket and start what it allows.
    const auto now = Clock::now();
    tokens = std::min(std::max(1.0, src.requests_per_s), tokens + src.requests_per_s * std::chrono::duration<double>(now - last_refill).count());
    last_refill = now;
    for (size_t scanned = 0; scanned < queue.size() && static_cast<int>(active.size()) < parallel && tokens >= 1.0 &&
                             now >= host_paused_until;) {
      if (queue.front()->not_before > now) {  // not yet: rotate it to the back
        queue.push_back(std::move(queue.front()));
        queue.pop_front();
        ++scanned;
        continue;
      }
      std::unique_ptr<Job> j = std::move(queue.front());
      queue.pop_front();
      tokens -= 1.0;
      ++j->attempts;
      j->body.clear();
      j->retry_after.clear();
      j->capture_date.clear();
      j->content_type.clear();
      const std::string url = expand(src.url_template, src, j->tile, o.key, session);
      j->easy = curl_easy_init();
      for (const auto& [name, value] : src.headers)
        j->headers = curl_slist_append(j->headers, (name + ": " + expand(value, src, j->tile, o.key, session)).c_str());
      auto ctx = std::make_unique<HeaderCtx>(HeaderCtx{j.get(), &src.capture_date_header});
      curl_easy_setopt(j->easy, CURLOPT_URL, url.c_str());
      curl_easy_setopt(j->easy, CURLOPT_HTTPHEADER, j->headers);
      curl_easy_setopt(j->easy, CURLOPT_USERAGENT, ua.c_str());
      curl_easy_setopt(j->easy, CURLOPT_WRITEFUNCTION, on_body);
      curl_easy_setopt(j->easy, CURLOPT_WRITEDATA, j.get());
      curl_easy_setopt(j->easy, CURLOPT_HEADERFUNCTION, on_header);
      curl_easy_setopt(j->easy, CURLOPT_HEADERDATA, ctx.get());
      curl_easy_setopt(j->easy, CURLOPT_TIMEOUT_MS, static_cast<long>(o.timeout_s * 1000));
      curl_easy_setopt(j->easy, CURLOPT_CONNECTTIMEOUT_MS, static_cast<long>(std::min(o.timeout_s, 10.0) * 1000));
      curl_easy_setopt(j->easy, CURLOPT_LOW_SPEED_LIMIT, 1L);
      curl_easy_setopt(j->easy, CURLOPT_LOW_SPEED_TIME, static_cast<long>(std::max(1.0, o.stall_s)));
      curl_easy_setopt(j->easy, CURLOPT_FOLLOWLOCATION, 1L);
      curl_easy_setopt(j->easy, CURLOPT_MAXREDIRS, 5L);
      curl_easy_setopt(j->easy, CURLOPT_ACCEPT_ENCODING, "");
      curl_easy_setopt(j->easy, CURLOPT_NOSIGNAL, 1L);
      curl_easy_setopt(j->easy, CURLOPT_PRIVATE, j.get());
      curl_multi_add_handle(multi, j->easy);
      header_ctx.push_back(std::move(ctx));
      active.push_back(std::move(j));
    }

    int running = 0;
    curl_multi_perform(multi, &running);
    int pending = 0;
    while (CURLMsg* msg = curl_multi_info_read(multi, &pending)) {
      if (msg->msg != CURLMSG_DONE) continue;
      Job* raw = nullptr;
      curl_easy_getinfo(msg->easy_handle, CURLINFO_PRIVATE, &raw);
      const CURLcode rc = msg->data.result;
      long code = 0;
      curl_easy_getinfo(msg->easy_handle, CURLINFO_RESPONSE_CODE, &code);
      curl_multi_remove_handle(multi, msg->easy_handle);
      curl_easy_cleanup(msg->easy_handle);
      auto it = std::find_if(active.begin(), active.end(), [&](const auto& a) { return a.get() == raw; });
      std::unique_ptr<Job> j = std::move(*it);
      active.erase(it);
      header_ctx.erase(std::remove_if(header_ctx.begin(), header_ctx.end(), [&](const auto& c) { return c->job == raw; }),
                       header_ctx.end());
      curl_slist_free_all(j->headers);
      j->headers = nullptr;
      j->easy = nullptr;
      report.bytes += static_cast<double>(j->body.size());

      if (rc != CURLE_OK) {
        const double d = backoff(j->attempts);
        retry(std::move(j), d, std::string("network: ") + curl_easy_strerror(rc));
        continue;
      }
      if (code == 429 || code == 503) {
        ++report.rate_limited;
        double wait = retry_after_s(j->retry_after);
        wait = wait >= 0 ? std::min(wait, o.max_retry_after_s) : backoff(j->attempts);
        // The whole host asked us to wait, not only this tile.
        host_paused_until = std::max(host_paused_until, Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                                          std::chrono::duration<double>(wait)));
        retry(std::move(j), wait, "HTTP " + std::to_string(code));
        continue;
      }
      if (code == 404 || code == 204) {
        no_imagery(std::move(j), "missing: HTTP " + std::to_string(code), "");
        continue;
      }
      if (code == 401 || code == 403) {
        ++auth_failures;
        if (successes == 0 && auth_failures >= 5) {
          curl_multi_cleanup(multi);
          throw FetchError("tile source '" + src.name + "' answers HTTP " + std::to_string(code) +
                           " to every request: check the API key or the session (--key)");
        }
        finish(std::move(j), true, "HTTP " + std::to_string(code) + " (key or session refused)");
        continue;
      }
      if (code >= 500 || code == 408) {
        const double d = backoff(j->attempts);
        retry(std::move(j), d, "HTTP " + std::to_string(code));
        continue;
      }
      if (code != 200) {
        finish(std::move(j), true, "HTTP " + std::to_string(code));
        continue;
      }
      const maps::TileCheck check = maps::check_tile_bytes(j->body);
      if (check.verdict == maps::TileVerdict::kBlank) {
        no_imagery(std::move(j), std::string("missing: ") + check.detail, "");
        continue;
      }
      if (!check.ok()) {
        ++report.invalid_bodies;
        if (check.verdict == maps::TileVerdict::kWrongSize) finish(std::move(j), true, check.detail);
        else {
          const double d = backoff(j->attempts);
          retry(std::move(j), d, std::string(maps::to_string(check.verdict)) + ": " + check.detail);
        }
        continue;
      }
      ++successes;
      const uint64_t h = maps::fnv1a64(j->body);
      const std::string hash = maps::hex64(h);
      placeholders.observe(h);
      if (placeholders.is_placeholder(h)) {
        ++report.placeholders;
        if (placeholders.just_became(h)) {
          // Earlier copies were stored before the repetition showed: demote them too.
          for (const auto& t : store.tiles_with_hash(hash)) {
            if (const auto pv = store.provenance(t); pv && pv->capture_date == "unknown" && report.capture_date_unknown > 0)
              --report.capture_date_unknown;
            store.record_miss(t, {src.name, now_iso, "unknown", "placeholder (repeated content)", hash});
            ++report.placeholders;
            if (t.zoom == o.fallback_zoom && use_fallback) --report.fallback_stored, ++report.no_imagery;
            else --report.stored, queue_fallback(t);
          }
        }
        no_imagery(std::move(j), "placeholder (repeated content)", hash);
        continue;
      }
      // M2: resolution at the tile's own latitude, and the capture date where the service sends one.
      const geo::LatLon nw = geo::tile_nw_corner(j->tile.x, j->tile.y, j->tile.zoom);
      const geo::LatLon se = geo::tile_nw_corner(j->tile.x + 1, j->tile.y + 1, j->tile.zoom);
      const double gsd = geo::ground_resolution_mpp((nw.lat_deg + se.lat_deg) / 2, j->tile.zoom);
      std::string validation = "ok";
      char buf[96];
      if (gsd > o.max_gsd_m) {
        std::snprintf(buf, sizeof buf, "; coarse: %.2f m/px > %.2f", gsd, o.max_gsd_m);
        validation += buf;
        ++report.flagged_coarse;
      }
      const double age = age_years(j->capture_date);
      if (std::isnan(age)) {
        ++report.capture_date_unknown;
      } else if (age > o.stale_years) {
        std::snprintf(buf, sizeof buf, "; stale: captured %.1f years ago", age);
        validation += buf;
        ++report.flagged_stale;
      }
      store.put_tile(j->tile, j->body,
                     {src.name, now_iso, std::isnan(age) ? "unknown" : j->capture_date.substr(0, 10), validation, hash});
      if (j->fallback) ++report.fallback_stored;
      else ++report.stored;
      finish(std::move(j), false, "");
    }
    if (seconds_since(last_commit) > 1.0) {
      batch->commit();
      last_commit = Clock::now();
    }
    if (o.on_progress && seconds_since(last_progress) >= o.progress_interval_s) {
      last_progress = Clock::now();
      FetchProgress p;
      p.total = std::max(report.planned - report.already_present, done);
      p.done = done;
      p.stored = report.stored + report.fallback_stored;
      p.failed = report.failed;
      p.bytes = report.bytes;
      p.elapsed_s = seconds_since(t0);
      p.tiles_per_s = p.elapsed_s > 0 ? static_cast<double>(done) / p.elapsed_s : 0.0;
      p.eta_s = p.tiles_per_s > 0 ? static_cast<double>(p.total - done) / p.tiles_per_s : 0.0;
      o.on_progress(p);
    }
    if (!active.empty()) curl_multi_poll(multi, nullptr, 0, 50, nullptr);
    else if (!queue.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  for (auto& j : active) {
    curl_multi_remove_handle(multi, j->easy);
    curl_easy_cleanup(j->easy);
    curl_slist_free_all(j->headers);
  }
  curl_multi_cleanup(multi);
  batch.reset();
  if (!src.attribution.empty()) store.set_metadata("attribution", src.attribution);
  report.wall_s = seconds_since(t0);
  return report;
}

}  // namespace orthonav::tilefetch
