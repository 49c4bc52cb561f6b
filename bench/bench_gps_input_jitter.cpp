// GPS_INPUT timing under load: the full FcLink (GPS_INPUT timer, heartbeat/telemetry thread,
// reader thread) sends to a UDP receiver on loopback while other threads keep every core busy
// (arithmetic and allocation churn). Prints the inter-send gap p50/p99/max seen by the receiver,
// with SCHED_FIFO for the timer (as `orthonav run` uses by default) and without. Target: p99 <= 110
// ms, max <= 150 ms at 10 Hz. Then Google Benchmark micro-benchmarks of the codec hot paths.
//
// bench_gps_input_jitter [--seconds 30] [--load-threads N] [--no-rt] [--no-micro] [benchmark flags]
#include <benchmark/benchmark.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/spdlog.h>

#include "fc/fc_link.hpp"
#include "link/udp_transport.hpp"
#include "mavlink/frame.hpp"
#include "mavlink/messages.hpp"
#include "mavlink/parser.hpp"
#include "mavlink/signing.hpp"

using namespace orthonav;
using clk = std::chrono::steady_clock;

namespace {

struct Result {
  std::size_t sends = 0;
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
  std::size_t over_200 = 0;
  fc::GpsInputStats sender;
};

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const std::size_t i = std::min(v.size() - 1, static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size()))) - 1);
  return v[i];
}

// Keeps one core busy: floating-point work and heap churn (the allocator lock is shared).
void burn(std::atomic<bool>& stop, unsigned seed) {
  std::mt19937 rng(seed);
  volatile double sink = 0;
  std::vector<std::unique_ptr<std::vector<double>>> pool(64);
  while (!stop.load(std::memory_order_relaxed)) {
    for (int i = 0; i < 2000; ++i) sink = sink + std::sqrt(static_cast<double>(rng() % 1000) + sink * 1e-9);
    auto& slot = pool[rng() % pool.size()];
    slot = std::make_unique<std::vector<double>>(1 + rng() % 4096, 1.0);
  }
}

Result run_once(double seconds, int load_threads, int rt_priority) {
  const int rx = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(rx, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t al = sizeof a;
  ::getsockname(rx, reinterpret_cast<sockaddr*>(&a), &al);

  fc::FcConfig cfg;
  cfg.gps.rate_hz = 10.0;
  cfg.gps.realtime_priority = rt_priority;
  cfg.request_streams = false;
  fc::GpsOutput out;
  out.lat_deg = 46.7;
  out.lon_deg = 10.2;
  out.alt_msl_m = 2000.0;
  out.horiz_accuracy_m = 12.0;
  out.hdop = 2.4;
  out.satellites_visible = 12;
  out.vn_mps = 25.0;
  out.ve_mps = 0.0;
  out.speed_accuracy_mps = 0.5;
  fc::FcLink link(cfg, std::make_unique<link::UdpTransport>(link::UdpConfig{"127.0.0.1", ntohs(a.sin_port), false}), {},
                  [out](const fc::TimeSample&) { return std::optional<fc::GpsOutput>(out); },
                  [] { return fc::TelemetryValues{1.0f, 12.0f, 1.0f}; });

  std::atomic<bool> stop{false};
  std::vector<std::thread> load;
  for (int i = 0; i < load_threads; ++i) load.emplace_back(burn, std::ref(stop), 1234u + static_cast<unsigned>(i));

  std::vector<double> arrivals;
  mavlink::Parser parser;
  if (rt_priority > 0) {
    // The receiver stands in for the autopilot's UART: its time stamps must not be the jitter source.
    sched_param sp{};
    sp.sched_priority = rt_priority - 1;
    pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
  }
  link.start();
  const auto t_end = clk::now() + std::chrono::duration_cast<clk::duration>(std::chrono::duration<double>(seconds));
  std::array<uint8_t, 2048> buf;
  while (clk::now() < t_end) {
    pollfd p{rx, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;
    const ssize_t n = ::recv(rx, buf.data(), buf.size(), 0);
    const double t = std::chrono::duration<double>(clk::now().time_since_epoch()).count();
    if (n <= 0) continue;
    parser.push(std::span<const uint8_t>(buf.data(), static_cast<std::size_t>(n)), [&](const mavlink::Frame& f) {
      if (f.msgid == mavlink::GpsInput::kId) arrivals.push_back(t);
    });
  }
  Result r;
  r.sender = link.gps_stats();
  link.stop();
  stop = true;
  for (auto& th : load) th.join();
  ::close(rx);
  if (rt_priority > 0) {
    sched_param sp{};
    pthread_setschedparam(pthread_self(), SCHED_OTHER, &sp);
  }

  std::vector<double> gaps_ms;
  for (std::size_t i = 1; i < arrivals.size(); ++i) gaps_ms.push_back((arrivals[i] - arrivals[i - 1]) * 1000.0);
  r.sends = arrivals.size();
  r.p50_ms = quantile(gaps_ms, 0.50);
  r.p99_ms = quantile(gaps_ms, 0.99);
  r.max_ms = gaps_ms.empty() ? 0 : *std::max_element(gaps_ms.begin(), gaps_ms.end());
  r.over_200 = static_cast<std::size_t>(std::count_if(gaps_ms.begin(), gaps_ms.end(), [](double g) { return g > 200.0; }));
  return r;
}

void report(const char* sched, double seconds, int load_threads, const Result& r) {
  const auto& s = r.sender;
  std::printf("gps_input_jitter sched=%s rate=10Hz load_threads=%d seconds=%.0f\n"
              "  inter-send gap (timer thread, 1 ms bins): p50=%.1f ms  p99=%.1f ms  max=%.2f ms  sent=%llu  late_ticks=%llu"
              "  realtime=%s\n"
              "  inter-arrival gap (UDP receiver, exact):  p50=%.2f ms  p99=%.2f ms  max=%.2f ms  received=%zu  gaps>200ms=%zu\n"
              "  target p99<=110 ms, max<=150 ms: send %s, arrival %s\n",
              sched, load_threads, seconds, s.gap_p50_ms, s.gap_p99_ms, s.gap_max_ms,
              static_cast<unsigned long long>(s.sent), static_cast<unsigned long long>(s.late_ticks),
              s.realtime ? "yes" : "no", r.p50_ms, r.p99_ms, r.max_ms, r.sends, r.over_200,
              (s.gap_p99_ms <= 110.0 && s.gap_max_ms <= 150.0) ? "MET" : "MISSED",
              (r.p99_ms <= 110.0 && r.max_ms <= 150.0) ? "MET" : "MISSED");
  std::fflush(stdout);
}

// ---- micro-benchmarks of the hot paths -------------------------------------------------------
mavlink::GpsInput sample_gps() {
  mavlink::GpsInput g;
  g.time_usec = 1700000000123456ULL;
  g.lat = 467000000;
  g.lon = 102000000;
  g.alt = 2000.0f;
  g.hdop = 2.4f;
  g.horiz_accuracy = 12.0f;
  g.fix_type = 3;
  g.satellites_visible = 12;
  return g;
}

void BM_EncodeGpsInput(benchmark::State& st) {
  const auto g = sample_gps();
  uint8_t seq = 0;
  for (auto _ : st) {
    auto f = mavlink::encode(g, {seq++, 1, 191});
    benchmark::DoNotOptimize(f);
  }
}
BENCHMARK(BM_EncodeGpsInput);

void BM_EncodeGpsInputSigned(benchmark::State& st) {
  const auto g = sample_gps();
  const auto key = mavlink::SigningKey::from_passphrase("bench");
  uint64_t ts = 1;
  for (auto _ : st) {
    const mavlink::SignParams sp{&key, 0, ts++};
    auto f = mavlink::encode(g, {0, 1, 191}, &sp);
    benchmark::DoNotOptimize(f);
  }
}
BENCHMARK(BM_EncodeGpsInputSigned);

void BM_ParseImuStream(benchmark::State& st) {
  std::vector<uint8_t> stream;
  for (int i = 0; i < 100; ++i) {
    mavlink::RawImu m;
    m.time_usec = static_cast<uint64_t>(i) * 10000;
    m.zacc = -1000;
    const auto f = mavlink::encode(m, {static_cast<uint8_t>(i), 1, 1});
    stream.insert(stream.end(), f.bytes().begin(), f.bytes().end());
  }
  mavlink::Parser p;
  std::size_t frames = 0;
  for (auto _ : st) p.push(stream, [&](const mavlink::Frame&) { ++frames; });
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations() * stream.size()));
  benchmark::DoNotOptimize(frames);
}
BENCHMARK(BM_ParseImuStream);

}  // namespace

int main(int argc, char** argv) {
  double seconds = 30.0;
  int load_threads = std::max(4, static_cast<int>(2 * std::thread::hardware_concurrency()));
  bool rt = true, micro = true;
  std::vector<char*> rest{argv[0]};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seconds" && i + 1 < argc) seconds = std::stod(argv[++i]);
    else if (a == "--load-threads" && i + 1 < argc) load_threads = std::stoi(argv[++i]);
    else if (a == "--no-rt") rt = false;
    else if (a == "--no-micro") micro = false;
    else rest.push_back(argv[i]);
  }
  spdlog::set_level(spdlog::level::warn);
  if (rt) report("SCHED_FIFO(10)", seconds, load_threads, run_once(seconds, load_threads, 10));
  report("SCHED_OTHER", seconds, load_threads, run_once(seconds, load_threads, 0));
  if (micro) {
    int n = static_cast<int>(rest.size());
    benchmark::Initialize(&n, rest.data());
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
  }
  return 0;
}
