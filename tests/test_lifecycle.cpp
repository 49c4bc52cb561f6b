// The service's lifecycle state machine (S1/S2) on scripted inputs, and the restart-recovery state
// file (S3): atomic writes, and refusal of stale, corrupt, foreign or impossible files.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "service/lifecycle.hpp"
#include "service/state_file.hpp"
#include "temp_dir_support.hpp"

using namespace orthonav::service;
namespace fs = std::filesystem;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_lifecycle");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

LifeInputs good(double t) {
  LifeInputs in;
  in.t_s = t;
  in.autopilot_alive = true;
  in.initialized = true;
  in.estimate_valid = true;
  in.sigma_h_m = 8.0;
  return in;
}

}  // namespace

TEST(Lifecycle, WalksFromBootToRunningAndAnnouncesEachTransition) {
  Lifecycle life;
  EXPECT_EQ(life.state(), LifeState::kBoot);
  LifeInputs in;
  in.t_s = 0.0;
  auto t = life.update(in);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kWaitFc);
  EXPECT_FALSE(life.gps_allowed());
  in.autopilot_alive = true;
  in.t_s = 1.0;
  t = life.update(in);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kInit);
  in.initialized = true;  // started, not yet valid: still INIT, no GPS_INPUT
  in.invalid_reason = "sigma-too-large";
  in.t_s = 2.0;
  EXPECT_FALSE(life.update(in));
  EXPECT_EQ(life.state(), LifeState::kInit);
  EXPECT_NE(life.reason().find("sigma-too-large"), std::string::npos);
  t = life.update(good(3.0));
  ASSERT_TRUE(t);
  EXPECT_EQ(t->from, LifeState::kInit);
  EXPECT_EQ(t->to, LifeState::kRunning);
  EXPECT_TRUE(life.gps_allowed());
  EXPECT_FALSE(life.update(good(4.0))) << "no transition without a change";
  EXPECT_EQ(life.history().size(), 3u);
}

TEST(Lifecycle, DegradesOnCameraLossRelocalizationAndDriftThenRecovers) {
  Lifecycle life(LifeConfig{10.0, 3.0, 0.0});
  life.update(good(0.0));
  ASSERT_EQ(life.state(), LifeState::kRunning);
  auto in = good(1.0);
  in.camera_expected = true;
  in.camera_ok = false;
  auto t = life.update(in);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kDegraded);
  EXPECT_EQ(t->reason, "camera lost: IMU only");
  EXPECT_TRUE(life.gps_allowed()) << "DEGRADED still feeds the autopilot, with honest accuracy";
  in.camera_ok = true;
  in.relocalizing = true;
  in.t_s = 2.0;
  EXPECT_FALSE(life.update(in)) << "same state, other reason";
  EXPECT_EQ(life.reason(), "re-localizing");
  in.relocalizing = false;
  in.sigma_h_m = 150.0;
  in.drift_budget_m = 100.0;
  in.t_s = 3.0;
  life.update(in);
  EXPECT_EQ(life.reason(), "drift budget exceeded");
  t = life.update(good(4.0));
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kRunning);
}

TEST(Lifecycle, AShortRelocalizationIsNotAnnounced) {
  Lifecycle life;  // degrade_hold_s 2
  life.update(good(0.0));
  auto in = good(1.0);
  in.relocalizing = true;
  EXPECT_FALSE(life.update(in));
  in.t_s = 2.5;
  EXPECT_FALSE(life.update(in));
  EXPECT_EQ(life.state(), LifeState::kRunning);
  EXPECT_FALSE(life.update(good(2.6))) << "over before the hold: no transition at all";
  in.t_s = 3.0;
  EXPECT_FALSE(life.update(in));
  in.t_s = 5.1;
  const auto t = life.update(in);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kDegraded);
  EXPECT_EQ(t->reason, "re-localizing");
}

TEST(Lifecycle, FailsafeAfterTenSecondsWithoutAValidEstimateAndResumesAfterThreeValid) {
  Lifecycle life(LifeConfig{10.0, 3.0, 0.0});
  life.update(good(0.0));
  auto bad = good(1.0);
  bad.estimate_valid = false;
  bad.invalid_reason = "stale-input";
  auto t = life.update(bad);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kDegraded);
  for (double s = 2.0; s < 10.9; s += 0.5) {
    bad.t_s = s;
    EXPECT_FALSE(life.update(bad).has_value() && life.state() == LifeState::kFailsafe) << s;
  }
  bad.t_s = 11.0;
  t = life.update(bad);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kFailsafe);
  EXPECT_NE(t->reason.find("no valid estimate for 10 s"), std::string::npos) << t->reason;
  EXPECT_FALSE(life.gps_allowed()) << "FAILSAFE: the autopilot falls back on its own dead reckoning";
  // A valid estimate must hold 3 s before GPS_INPUT resumes; a relapse restarts the count.
  EXPECT_FALSE(life.update(good(12.0)));
  EXPECT_FALSE(life.update(good(14.0)));
  bad.t_s = 14.5;
  life.update(bad);
  EXPECT_FALSE(life.update(good(15.0)));
  EXPECT_FALSE(life.update(good(17.5)));
  EXPECT_EQ(life.state(), LifeState::kFailsafe);
  t = life.update(good(18.0));
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kDegraded);
  EXPECT_TRUE(life.gps_allowed());
  t = life.update(good(18.1));
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kRunning);
}

TEST(Lifecycle, LosingTheAutopilotIsWaitFcFromAnyState) {
  Lifecycle life;
  life.update(good(0.0));
  auto in = good(1.0);
  in.autopilot_alive = false;
  const auto t = life.update(in);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kWaitFc);
  EXPECT_EQ(t->reason, "autopilot link lost");
  EXPECT_FALSE(life.gps_allowed());
  EXPECT_EQ(life.update(good(2.0))->to, LifeState::kRunning);
}

namespace {
fs::path temp_file(const std::string& name) {
  const fs::path d = kTempRoot / "state";
  fs::create_directories(d);
  return d / name;
}

SavedState sample_state(double wall) {
  SavedState s;
  s.wall_time_unix_s = wall;
  s.position = {46.7951234, 10.2454321, 2050.5};
  s.v_ned_mps = {20.1, -15.2, 0.3};
  s.sigma_h_m = 7.5;
  s.roll_rad = 0.1, s.pitch_rad = -0.02, s.yaw_rad = 2.5;
  s.accel_bias_mps2 = {0.01, -0.02, 0.03};
  s.gyro_bias_radps = {1e-4, -2e-4, 3e-4};
  s.heading_offset_rad = 0.035, s.heading_offset_sigma_rad = 0.004;
  s.vo_scale = 0.987, s.vo_scale_sigma = 0.003;
  s.camera_tilt_rad = {0.0104, -0.0071}, s.camera_tilt_sigma_rad = 0.0021;
  s.camera_time_offset_s = 0.0412, s.camera_time_offset_sigma_s = 0.0031;
  s.since_last_fix_s = 1.5;
  s.source = "sat";
  return s;
}
}  // namespace

TEST(StateFile, RoundTripsExactlyAndLeavesNoTemporaryFile) {
  const fs::path p = temp_file("ok.json");
  const double now = unix_now_s();
  save_state(p.string(), sample_state(now - 3.0));
  EXPECT_FALSE(fs::exists(p.string() + ".tmp"));
  const auto r = load_state(p.string(), now, 600.0);
  ASSERT_TRUE(std::holds_alternative<SavedState>(r)) << std::get<StateRefused>(r).reason;
  const auto& s = std::get<SavedState>(r);
  const SavedState e = sample_state(now - 3.0);
  EXPECT_EQ(s.position.lat_deg, e.position.lat_deg);
  EXPECT_EQ(s.position.lon_deg, e.position.lon_deg);
  EXPECT_EQ(s.position.alt_m, e.position.alt_m);
  EXPECT_EQ(s.v_ned_mps, e.v_ned_mps);
  EXPECT_EQ(s.accel_bias_mps2, e.accel_bias_mps2);
  EXPECT_EQ(s.gyro_bias_radps, e.gyro_bias_radps);
  EXPECT_EQ(s.heading_offset_rad, e.heading_offset_rad);
  EXPECT_EQ(s.vo_scale, e.vo_scale);
  EXPECT_EQ(s.vo_scale_sigma, e.vo_scale_sigma);
  EXPECT_EQ(s.camera_tilt_rad, e.camera_tilt_rad);
  EXPECT_EQ(s.camera_tilt_sigma_rad, e.camera_tilt_sigma_rad);
  EXPECT_EQ(s.camera_time_offset_s, e.camera_time_offset_s);
  EXPECT_EQ(s.camera_time_offset_sigma_s, e.camera_time_offset_sigma_s);
  EXPECT_EQ(s.yaw_rad, e.yaw_rad);
  EXPECT_EQ(s.source, "sat");
  // Overwriting replaces it whole.
  SavedState moved = e;
  moved.position.lat_deg += 0.001;
  save_state(p.string(), moved);
  EXPECT_EQ(std::get<SavedState>(load_state(p.string(), now, 600.0)).position.lat_deg, moved.position.lat_deg);
}

TEST(StateFile, RefusesStaleCorruptForeignAndImpossibleFiles) {
  const double now = unix_now_s();
  auto refused = [&](const fs::path& p, double max_age = 600.0) {
    const auto r = load_state(p.string(), now, max_age);
    return std::holds_alternative<StateRefused>(r) ? std::get<StateRefused>(r).reason : std::string();
  };
  EXPECT_NE(refused(temp_file("missing.json")).find("no state file"), std::string::npos);
  const fs::path stale = temp_file("stale.json");
  save_state(stale.string(), sample_state(now - 700.0));
  EXPECT_NE(refused(stale).find("stale"), std::string::npos);
  EXPECT_EQ(refused(stale, 800.0), "");
  const fs::path future = temp_file("future.json");
  save_state(future.string(), sample_state(now + 3600.0));
  EXPECT_NE(refused(future).find("future"), std::string::npos);
  // A torn write, a flipped digit, another version, NaN and an absurd bias.
  const fs::path torn = temp_file("torn.json");
  std::ofstream(torn) << R"({"state": {"lat_deg": 46.8)";
  EXPECT_NE(refused(torn).find("unreadable"), std::string::npos);
  const fs::path edited = temp_file("edited.json");
  save_state(edited.string(), sample_state(now));
  {
    std::ifstream in(edited);
    std::string text((std::istreambuf_iterator<char>(in)), {});
    const auto pos = text.find("46.795");
    ASSERT_NE(pos, std::string::npos);
    text[pos + 5] = '9';
    std::ofstream(edited) << text;
  }
  EXPECT_NE(refused(edited).find("checksum"), std::string::npos);
  SavedState bad = sample_state(now);
  bad.v_ned_mps.x() = std::nan("");
  const fs::path nan_file = temp_file("nan.json");
  save_state(nan_file.string(), bad);
  EXPECT_FALSE(refused(nan_file).empty());
  bad = sample_state(now);
  bad.accel_bias_mps2 = {30.0, 0, 0};
  const fs::path absurd = temp_file("absurd.json");
  save_state(absurd.string(), bad);
  EXPECT_NE(refused(absurd).find("implausible"), std::string::npos);
}

TEST(StateFile, UnwritableFolderIsAClearError) {
  EXPECT_THROW(save_state("/proc/orthonav-no-such-dir/state.json", sample_state(unix_now_s())), std::runtime_error);
}

TEST(Lifecycle, ThermalCriticalIsADegradationNotAFailsafe) {
  Lifecycle life(LifeConfig{10.0, 3.0, 0.0});
  life.update(good(0.0));
  auto hot = good(1.0);
  hot.thermal_critical = true;
  const auto t = life.update(hot);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->to, LifeState::kDegraded);
  EXPECT_EQ(t->reason, "thermal: over 80 C, VO + IMU only");
  EXPECT_TRUE(life.gps_allowed()) << "VO + IMU still feed the autopilot, at LOW confidence";
  ASSERT_TRUE(life.update(good(2.0)));
  EXPECT_EQ(life.state(), LifeState::kRunning);
}
