// Whole-pipeline benchmark on one core (cv::setNumThreads(1)): simulates a flight over the bundled
// Ftan orthophoto (960x720 camera, seasonal change, turns, a cloud span), replays it through IMU + VO +
// satellite matching + ESKF and prints the real-time factor, per-stage times and the CPU seconds the
// pipeline needs per flight second.
//   bench_pipeline [--duration-s=S] [--keep=DIR]
#include <opencv2/core.hpp>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <string>

#include "replay/replay.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

namespace {
double process_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}
}  // namespace

int main(int argc, char** argv) {
  double duration_s = 120.0;
  std::string keep;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--duration-s=", 13) == 0) duration_s = std::max(20.0, std::atof(argv[i] + 13));
    else if (std::strncmp(argv[i], "--keep=", 7) == 0) keep = argv[i] + 7;
    else {
      std::fprintf(stderr, "usage: bench_pipeline [--duration-s=S] [--keep=DIR]\n");
      return 2;
    }
  }
  cv::setNumThreads(1);
  const fs::path dir = keep.empty() ? fs::temp_directory_path() / ("orthonav_bench_pipeline_" + std::to_string(::getpid()))
                                    : fs::path(keep);
  sim::SimConfig cfg;
  cfg.map_path = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
  cfg.route_file = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";
  cfg.seed = 7;
  cfg.duration_s = duration_s;
  cfg.altitude_agl_m = 400.0;
  cfg.ground_elevation_m = 1650.0;
  cfg.blank_spans_s = {{0.5 * duration_s, 0.5 * duration_s + 10.0}};
  cfg.out_dir = dir / "dataset";
  sim::simulate(cfg);

  const double cpu0 = process_cpu_s();
  const replay::ReplayReport r = replay::replay_dataset(dir / "dataset", dir / "report", {});
  const double cpu_s = process_cpu_s() - cpu0;
  const auto& s = r.score;
  std::printf("pipeline on one core, %d frames (%.0f s flight, 960x720 at 3 fps):\n", s.frames, s.timings.flight_duration_s);
  std::printf("  real-time factor %.1fx (wall %.1f s); CPU %.2f s per flight second (incl. JPEG decode, scoring)\n",
              s.realtime_factor, s.timings.wall_s, cpu_s / std::max(1.0, s.timings.flight_duration_s));
  for (const auto& st : s.timings.stages)
    std::printf("  %-9s mean %7.1f ms  max %7.1f ms  (%ld calls)\n", st.stage.c_str(), st.calls ? st.total_ms / double(st.calls) : 0.0,
                st.max_ms, st.calls);
  std::printf("  accuracy: within 20 m %.1f %%, median %.1f m\n", 100 * s.within_20m, s.median_m);
  if (keep.empty()) fs::remove_all(dir);
  return 0;
}
