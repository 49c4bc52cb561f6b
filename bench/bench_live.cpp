// The live service in real time against the simulated autopilot: exposure-to-fused latency
// (p50/p99), CPU seconds per flight second, RSS over the run (sampled every 10 s) and GPS_INPUT
// rate and gaps. Default: 1000 s = 3000 frames at 1280x720, 3 fps, over the bundled Ftan map.
// Run on demand: build/bin/bench_live [--seconds S] [--camera-config FILE] [--out DIR]
// The rendered camera (the simulator's, which an aircraft does not have) is reported apart.
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <algorithm>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

extern char** environ;
namespace fs = std::filesystem;

namespace {

pid_t spawn(const std::vector<std::string>& args, const fs::path& out, const fs::path& err) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

// RSS (MiB) and CPU seconds (user + system) of a running process.
bool sample(pid_t pid, double& rss_mib, double& cpu_s) {
  std::ifstream st("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(st, line)) return false;
  std::istringstream ss(line.substr(line.rfind(')') + 2));
  std::vector<std::string> f;
  for (std::string x; ss >> x;) f.push_back(x);
  if (f.size() < 22) return false;
  const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
  cpu_s = (std::stod(f[11]) + std::stod(f[12])) / tick;  // utime, stime (fields 14, 15)
  rss_mib = std::stod(f[21]) * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  double seconds = 1000.0;
  std::string cam = std::string(ORTHONAV_SOURCE_DIR) + "/data/cameras/sim_1280x720.yaml";
  fs::path out = fs::temp_directory_path() / "orthonav_bench_live";
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--seconds")) seconds = std::stod(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--camera-config")) cam = argv[i + 1];
    else if (!std::strcmp(argv[i], "--out")) out = argv[i + 1];
  }
  const std::string cli = std::string(ORTHONAV_SOURCE_DIR) + "/build/bin/orthonav";
  const std::string map = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  const std::string route = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";
  fs::remove_all(out);
  fs::create_directories(out);
  const std::string port = std::to_string(25000 + getpid() % 5000);
  const std::string secs = std::to_string(seconds);
  const pid_t sim = spawn({cli, "autopilot-sim", "--map", map, "--route", route, "--seed", "11", "--ground-elevation-m", "1650",
                           "--duration-s", secs, "--blank", "200:212", "--listen", "tcp://127.0.0.1:" + port, "--out",
                           (out / "sim").string()},
                          out / "sim.out", out / "sim.err");
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const pid_t run = spawn({cli, "run", "--fc", "tcp://127.0.0.1:" + port, "--camera", "render:" + map + ",season=1.0,seed=11",
                           "--camera-config", cam, "--map", map, "--ground-elevation-m", "1650", "--status-every-s", "10",
                           "--duration-s", std::to_string(seconds + 15)},
                          out / "run.out", out / "run.err");
  if (sim < 0 || run < 0) {
    std::fprintf(stderr, "bench_live: cannot start %s (build it first)\n", cli.c_str());
    return 1;
  }
  std::printf("bench_live: %.0f s in real time (%.0f frames at 3 fps), camera %s; samples every 10 s\n", seconds,
              3 * seconds, cam.c_str());
  std::printf("%8s %10s %10s\n", "t_s", "rss_MiB", "cpu_s");
  std::vector<std::pair<double, double>> rss;  // (t, MiB)
  double cpu0 = -1, cpu_last = 0, t_cpu0 = 0, t_last = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (;;) {
    int st = 0;
    if (waitpid(run, &st, WNOHANG) == run) break;
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    double r = 0, c = 0;
    if (sample(run, r, c) && t <= seconds) {
      // CPU from the first sample after start-up (map loading) to the last one in flight.
      if (cpu0 < 0 && t >= 20) {
        cpu0 = c;
        t_cpu0 = t;
      }
      cpu_last = c;
      t_last = t;
      rss.push_back({t, r});
      std::printf("%8.0f %10.1f %10.1f\n", t, r, c);
      std::fflush(stdout);
    }
    std::this_thread::sleep_for(std::chrono::seconds(10));
  }
  int st = 0;
  waitpid(sim, &st, 0);
  nlohmann::json status, score;
  std::ifstream ro(out / "run.out");
  for (std::string line; std::getline(ro, line);)
    if (line.find("final_status") != std::string::npos) status = nlohmann::json::parse(line)["final_status"];
  std::ifstream so(out / "sim" / "score.json");
  if (so) score = nlohmann::json::parse(so);
  if (status.is_null() || score.is_null()) {
    std::fprintf(stderr, "bench_live: no final status or score (logs in %s)\n", out.c_str());
    return 1;
  }
  const auto& lat = status["estimator"]["latency"];
  const double flight_s = t_last - t_cpu0;
  const double render_cpu = status["camera"].value("source_cpu_s", 0.0);
  const double cpu = cpu_last - cpu0;
  // RSS drift: the mean of the last quarter of samples against the second quarter (after start-up).
  double q2 = 0, q4 = 0;
  int n2 = 0, n4 = 0;
  for (std::size_t i = 0; i < rss.size(); ++i) {
    if (i >= rss.size() / 4 && i < rss.size() / 2) q2 += rss[i].second, ++n2;
    if (i >= 3 * rss.size() / 4) q4 += rss[i].second, ++n4;
  }
  std::printf("\nframes processed %d; exposure -> VO fused p50 %.1f ms, p99 %.1f ms, max %.1f ms (last %d frames)\n",
              status["estimator"]["frames_processed"].get<int>(), lat["exposure_to_vo_fused"]["p50_ms"].get<double>(),
              lat["exposure_to_vo_fused"]["p99_ms"].get<double>(), lat["exposure_to_vo_fused"]["max_ms"].get<double>(),
              lat["exposure_to_vo_fused"]["n"].get<int>());
  std::printf("keyframe -> fix fused p50 %.1f ms, p99 %.1f ms\n", lat["keyframe_to_fix_fused"]["p50_ms"].get<double>(),
              lat["keyframe_to_fix_fused"]["p99_ms"].get<double>());
  std::printf("CPU per flight second: %.3f s (all threads), of which the simulated camera's rendering %.3f s: "
              "pipeline + link %.3f s\n",
              cpu / flight_s, render_cpu / seconds, cpu / flight_s - render_cpu / seconds);
  std::printf("RSS: %.0f MiB at start, mean %.0f MiB (2nd quarter) -> %.0f MiB (last quarter), max %.0f MiB\n",
              rss.empty() ? 0.0 : rss.front().second, n2 ? q2 / n2 : 0.0, n4 ? q4 / n4 : 0.0,
              rss.empty() ? 0.0 : std::max_element(rss.begin(), rss.end(), [](auto& a, auto& b) { return a.second < b.second; })->second);
  std::printf("GPS_INPUT: %.2f Hz, gap p99 %.1f ms, max %.1f ms; within 20 m %.1f %%, median %.2f m\n",
              score["rate_hz"].get<double>(), score["gap_p99_ms"].get<double>(), score["gap_max_ms"].get<double>(),
              100 * score["within_20m"].get<double>(), score["median_m"].get<double>());
  return 0;
}
