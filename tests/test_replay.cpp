// End to end: a simulated flight written to disk, replayed and scored; the score reproduces from the
// written files, the estimator's output does not depend on truth being present, and the CLI turns
// bad input into clear errors.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "replay/replay.hpp"
#include "sim/simulator.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_replay");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

const std::string kNaip2012 = std::string(ORTHONAV_SHARED_DIR) + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_20120731.tif";

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct CommandResult {
  int exit_code;
  std::string output;
};

CommandResult run_cli(const std::string& args) {
  const std::string cmd = std::string(ORTHONAV_CLI) + " " + args + " 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  std::string out;
  char buf[512];
  while (pipe && fgets(buf, sizeof buf, pipe)) out += buf;
  const int status = pipe ? pclose(pipe) : -1;
  return {WEXITSTATUS(status), out};
}

// One small flight shared by the tests in this file (simulated once).
const fs::path& flight_dir() {
  static const fs::path dir = [] {
    const fs::path d = kTempRoot / "flight";
    sim::SimConfig cfg;
    cfg.map_path = kNaip2012;
    cfg.seed = 11;
    cfg.duration_s = 40.0;
    cfg.altitude_agl_m = 600.0;
    cfg.image_width_px = 320;
    cfg.image_height_px = 240;
    cfg.out_dir = d;
    sim::simulate(cfg);
    return d;
  }();
  return dir;
}

}  // namespace

TEST(Replay, ScoresASimulatedFlightAndReproducesFromFiles) {
  const fs::path out = flight_dir().parent_path() / "run1";
  const auto report = replay::replay_dataset(flight_dir(), out, {});
  ASSERT_TRUE(report.has_truth);
  EXPECT_EQ(report.score.frames, static_cast<int>(dataset::load_dataset(flight_dir()).frames.size()));
  EXPECT_GT(report.score.coverage, 0.99);  // dead reckoning always has an estimate this early
  EXPECT_GT(report.score.distance_km, 0.5);
  for (const char* f : {"estimates.csv", "timings.json", "score.json", "per_frame.csv", "track.png", "error.png"})
    EXPECT_TRUE(fs::exists(out / f)) << f;

  const auto json = nlohmann::json::parse(read_file(out / "score.json"));
  for (const char* key : {"frames", "coverage", "within_10m", "within_20m", "within_50m", "median_m", "rmse_m", "max_m",
                          "calib_1x", "calib_2x", "realtime_factor"})
    EXPECT_TRUE(json.contains(key)) << key;
  EXPECT_NEAR(json["median_m"].get<double>(), report.score.median_m, 1e-9);

  // `orthonav score` on the written estimates gives the same accuracy figures.
  const fs::path rescored = flight_dir().parent_path() / "rescored";
  const auto r = run_cli("score " + out.string() + " --truth " + flight_dir().string() + " --out " + rescored.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto json2 = nlohmann::json::parse(read_file(rescored / "score.json"));
  for (const char* key : {"frames", "coverage", "within_10m", "within_20m", "within_50m", "median_m", "rmse_m", "max_m",
                          "calib_1x", "calib_2x"})
    EXPECT_EQ(json[key], json2[key]) << key;
}

TEST(Replay, IsDeterministicAndNeverReadsTruth) {
  const fs::path base = flight_dir().parent_path();
  replay::replay_dataset(flight_dir(), base / "a", {});
  // A copy of the flight without truth.csv must produce byte-identical estimates.
  const fs::path blind = base / "blind";
  fs::remove_all(blind);
  fs::copy(flight_dir(), blind, fs::copy_options::recursive);
  fs::remove(blind / "truth.csv");
  const auto report = replay::replay_dataset(blind, base / "b", {});
  EXPECT_FALSE(report.has_truth);
  EXPECT_EQ(read_file(base / "a" / "estimates.csv"), read_file(base / "b" / "estimates.csv"));
}

TEST(ReplayCli, MalformedInputGetsAClearError) {
  const fs::path bad = flight_dir().parent_path() / "bad";
  fs::remove_all(bad);
  fs::copy(flight_dir(), bad, fs::copy_options::recursive);
  {
    std::ofstream f(bad / "frames.csv", std::ios::app);
    f << "12.5x,frames/000001.jpg,1000,0,0,0\n";
  }
  auto r = run_cli("replay " + bad.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("frames.csv:"), std::string::npos) << r.output;

  r = run_cli("replay /nonexistent/flight");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("/nonexistent/flight"), std::string::npos) << r.output;

  r = run_cli("simulate --map " + kNaip2012 + " --out /tmp/x --blank 30:10");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--blank"), std::string::npos) << r.output;
}

TEST(ReplayCli, CorruptFrameIsCountedNotFatal) {
  const fs::path dir = flight_dir().parent_path() / "corrupt";
  fs::remove_all(dir);
  fs::copy(flight_dir(), dir, fs::copy_options::recursive);
  const auto ds = dataset::load_dataset(dir);
  std::ofstream(dir / ds.frames[3].image, std::ios::binary | std::ios::trunc) << "not a jpeg";
  const auto report = replay::replay_dataset(dir, dir / "run", {});
  EXPECT_EQ(report.frames_unreadable, 1);
  EXPECT_EQ(report.score.frames, static_cast<int>(ds.frames.size()));
}
