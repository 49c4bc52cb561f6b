// `orthonav match` end to end: a frame rendered from NAIP 2020 matched against NAIP 2012 prints a
// JSON fix near the truth and writes the picture; a wrong prior prints "no fix" (exit 3).
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

namespace fs = std::filesystem;

namespace {

const std::string kNaip = std::string(ORTHONAV_SHARED_DIR) + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_";

struct CliRun {
  int code = -1;
  std::string out;
};

CliRun run(const std::string& args) {
  CliRun r;
  const std::string cmd = std::string(ORTHONAV_CLI) + " match " + args + " 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  while (fgets(buf.data(), int(buf.size()), p)) r.out += buf.data();
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

}  // namespace

TEST(MatchCli, CrossDateFixAsJsonWithPicture) {
  const fs::path pic = fs::temp_directory_path() / ("orthonav_match_" + std::to_string(::getpid()) + ".png");
  const CliRun r = run("--map " + kNaip + "20120731.tif --render-from " + kNaip +
                    "20200831.tif --lat 47.0205 --lon -99.155 --heading-deg 35 --height-m 900 --sigma-m 50"
                    " --prior-offset-east-m 60 --prior-offset-north-m -40 --picture " + pic.string());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["fix"].get<bool>());
  EXPECT_EQ(j["reason"], "fix");
  EXPECT_LT(j["error_vs_render_position_m"].get<double>(), 20.0);
  EXPECT_GT(j["cov_ne_m2"][0][0].get<double>(), 0.0);
  EXPECT_GE(j["diagnostics"]["patches_inliers"].get<int>(), 5);
  EXPECT_TRUE(fs::exists(pic));
  fs::remove(pic);
}

TEST(MatchCli, WrongPriorIsNoFixExitCode3) {
  const CliRun r = run("--map " + kNaip + "20120731.tif --render-from " + kNaip +
                    "20200831.tif --lat 47.0205 --lon -99.155 --heading-deg 35 --height-m 900 --sigma-m 30"
                    " --prior-offset-east-m 900");
  ASSERT_EQ(r.code, 3) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_FALSE(j["fix"].get<bool>());
  EXPECT_NE(j["reason"], "fix");
  EXPECT_FALSE(j.contains("lat_deg"));
}

TEST(MatchCli, BadArgumentsFailCleanly) {
  EXPECT_NE(run("--map /nonexistent.tif --image /nonexistent.png --lat 1 --lon 2").code, 0);
  EXPECT_NE(run("--map " + kNaip + "20120731.tif --lat 47 --lon -99").code, 0);  // no image
}
