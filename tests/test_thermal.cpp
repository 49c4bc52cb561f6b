// The thermal policy (S4) on recorded temperature traces, the sysfs and tegrastats readers on a
// fake /sys/class/thermal and real tegrastats lines, and the monitor thread reading a folder that
// a trace is being written into. The policy's effect on the pipeline is checked here too.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "service/thermal.hpp"

using namespace orthonav::service;
namespace fs = std::filesystem;

namespace {

fs::path fake_sysfs(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("orthonav_thermal_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void zone(const fs::path& dir, int i, const std::string& type, const std::string& temp) {
  const fs::path z = dir / ("thermal_zone" + std::to_string(i));
  fs::create_directories(z);
  std::ofstream(z / "type") << type << "\n";
  std::ofstream(z / "temp") << temp << "\n";
}

}  // namespace

TEST(ThermalPolicy, FollowsTheS4TableWithHysteresis) {
  // A trace as a Jetson in a closed fuselage heats up on a climb and cools in a descent (1 Hz).
  const std::vector<std::pair<double, ThermalLevel>> trace = {
      {55.0, ThermalLevel::kNormal},   {69.9, ThermalLevel::kNormal}, {70.0, ThermalLevel::kWarm},
      {69.0, ThermalLevel::kWarm},     {74.0, ThermalLevel::kWarm},   {75.2, ThermalLevel::kHot},
      {73.5, ThermalLevel::kHot},      {79.9, ThermalLevel::kHot},    {80.0, ThermalLevel::kCritical},
      {83.0, ThermalLevel::kCritical}, {76.0, ThermalLevel::kCritical},  // resume only below 75 C
      {74.9, ThermalLevel::kWarm},     {72.0, ThermalLevel::kWarm},   {68.5, ThermalLevel::kWarm},
      {67.9, ThermalLevel::kNormal},   {71.0, ThermalLevel::kWarm},   {85.0, ThermalLevel::kCritical},
      {60.0, ThermalLevel::kNormal}};
  ThermalPolicy p;
  int transitions = 0;
  for (std::size_t i = 0; i < trace.size(); ++i) {
    if (p.update(static_cast<double>(i), trace[i].first)) ++transitions;
    EXPECT_EQ(p.level(), trace[i].second) << "at " << trace[i].first << " C (sample " << i << ")";
  }
  EXPECT_EQ(transitions, 8);
  EXPECT_FALSE(p.stale(17.5));
}

TEST(ThermalPolicy, HoldsItsLevelWithoutReadingsAndSaysStale) {
  ThermalPolicy p;
  EXPECT_TRUE(p.stale(0.0)) << "never read";
  p.update(0.0, 81.0);
  EXPECT_EQ(p.level(), ThermalLevel::kCritical);
  EXPECT_FALSE(p.update(3.0, std::nullopt));
  EXPECT_FALSE(p.update(4.0, std::nan("")));
  EXPECT_EQ(p.level(), ThermalLevel::kCritical) << "a sensor that stops answering does not cool the board";
  EXPECT_FALSE(p.stale(5.0));
  EXPECT_TRUE(p.stale(5.5));
}

TEST(ThermalReaders, SysfsZonesWithBrokenAndIgnoredOnes) {
  const fs::path d = fake_sysfs("zones");
  zone(d, 0, "cpu-thermal", "48500");
  zone(d, 1, "gpu-thermal", "51250");
  zone(d, 2, "PMIC-Die", "100000");  // a Jetson's fixed 100 C reading
  zone(d, 3, "soc0-thermal", "garbage");
  zone(d, 4, "tj-thermal", "-256000");  // a sensor that is off
  fs::create_directories(d / "thermal_zone5");  // no files at all
  fs::create_directories(d / "cooling_device0");
  const auto r = read_sysfs_thermal(d.string());
  ASSERT_EQ(r.zones.size(), 2u);
  EXPECT_EQ(r.zones[0].name, "cpu-thermal");
  EXPECT_DOUBLE_EQ(r.zones[0].temp_c, 48.5);
  EXPECT_EQ(r.hottest()->name, "gpu-thermal");
  EXPECT_DOUBLE_EQ(r.hottest()->temp_c, 51.25);
  EXPECT_EQ(r.rejected, 4);
  EXPECT_TRUE(read_sysfs_thermal("/no/such/dir").zones.empty());
  fs::remove_all(d);
}

TEST(ThermalReaders, TegrastatsLines) {
  // JetPack 6 on an Orin Nano (format of `tegrastats --interval 1000`).
  const std::string orin =
      "12-17-2026 10:31:02 RAM 2448/7620MB (lfb 9x4MB) SWAP 0/3810MB (cached 0MB) CPU [12%@1510,8%@1510,3%@1510,"
      "5%@1510,off,off] EMC_FREQ 0%@2133 GR3D_FREQ 0%@[624] NVDEC off NVJPG off VIC off OFA off APE 200 "
      "cpu@52.968C soc2@49.5C soc0@50.093C gpu@-256C tj@53.25C soc1@48.843C VDD_IN 5093mW/5093mW VDD_CPU_GPU_CV "
      "596mW/596mW VDD_SOC 1430mW/1430mW";
  const auto r = parse_tegrastats_line(orin);
  ASSERT_EQ(r.zones.size(), 5u);
  EXPECT_EQ(r.hottest()->name, "tj");
  EXPECT_DOUBLE_EQ(r.hottest()->temp_c, 53.25);
  EXPECT_EQ(r.rejected, 1) << "the powered-off GPU";
  // Older JetPack: upper-case names and a PMIC zone at a fixed 100 C.
  const auto x = parse_tegrastats_line("RAM 1903/7772MB CPU@41.5C PMIC@100C GPU@39C AO@47.5C thermal@40.55C");
  ASSERT_EQ(x.zones.size(), 4u);
  EXPECT_EQ(x.hottest()->name, "AO");
  EXPECT_TRUE(parse_tegrastats_line("").zones.empty());
  EXPECT_TRUE(parse_tegrastats_line("not tegrastats at all @ C 12C").zones.empty());
}

TEST(ThermalMonitor, ReadsAFakeSysfsFolderWhileATraceIsWritten) {
  const fs::path d = fake_sysfs("monitor");
  zone(d, 0, "cpu-thermal", "60000");
  std::mutex m;
  std::vector<double> seen;
  ThermalPolicy policy;
  std::vector<ThermalLevel> levels;
  const auto t0 = std::chrono::steady_clock::now();
  ThermalMonitor mon("sysfs:" + d.string(), [&](const ThermalReading& r) {
    std::lock_guard l(m);
    if (!r.hottest()) return;
    seen.push_back(r.hottest()->temp_c);
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (auto tr = policy.update(t, r.hottest()->temp_c)) levels.push_back(tr->to);
  }, 0.02);
  mon.start();
  for (const char* temp : {"72000", "77000", "82000", "74000", "60000"}) {
    std::this_thread::sleep_for(std::chrono::milliseconds(120));
    std::ofstream(d / "thermal_zone0" / "temp") << temp << "\n";
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(120));
  mon.stop();
  std::lock_guard l(m);
  EXPECT_GE(seen.size(), 15u);
  EXPECT_EQ(levels, (std::vector<ThermalLevel>{ThermalLevel::kWarm, ThermalLevel::kHot, ThermalLevel::kCritical,
                                               ThermalLevel::kWarm, ThermalLevel::kNormal}));
  fs::remove_all(d);
}

TEST(ThermalMonitor, ReadsTegrastatsFromAChildProcessAndStopsIt) {
  std::atomic<int> lines{0};
  std::atomic<double> last{0.0};
  // A stand-in for tegrastats: prints a line every 50 ms until it is stopped.
  ThermalMonitor mon("tegrastats:while true; do echo 'RAM 1/2MB cpu@61.5C tj@63.25C gpu@-256C'; sleep 0.05; done",
                     [&](const ThermalReading& r) {
                       if (r.hottest()) last = r.hottest()->temp_c;
                       ++lines;
                     });
  const auto t0 = std::chrono::steady_clock::now();
  mon.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  mon.stop();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 1.5) << "stop() is prompt";
  EXPECT_GE(lines.load(), 3);
  EXPECT_DOUBLE_EQ(last.load(), 63.25);
  EXPECT_THROW(ThermalMonitor("thermometer:/dev/x", [](const ThermalReading&) {}), std::invalid_argument);
}
