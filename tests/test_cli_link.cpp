// The link commands of the real executable: `orthonav mavlink dump` on raw captures and .tlog
// files with garbage in them, and `orthonav run` refusing bad options with actionable messages.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "mavlink/frame.hpp"
#include "mavlink/messages.hpp"
#include "mavlink/tlog_reader.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using namespace orthonav::mavlink;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_cli_link");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

struct CliResult {
  int rc = -1;
  std::string out, err;
};

CliResult run_cli(const std::string& args) {
  const fs::path dir = kTempRoot;
  fs::create_directories(dir);
  const fs::path out = dir / "cli.out";
  const fs::path err = dir / "cli.err";
  const std::string cmd = std::string(ORTHONAV_CLI) + " " + args + " > " + out.string() + " 2> " + err.string();
  CliResult r;
  const int st = std::system(cmd.c_str());
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  auto slurp = [](const fs::path& p) {
    std::ifstream in(p);
    return std::string((std::istreambuf_iterator<char>(in)), {});
  };
  r.out = slurp(out);
  r.err = slurp(err);
  fs::remove(out);
  fs::remove(err);
  return r;
}

std::vector<nlohmann::json> lines(const std::string& text) {
  std::vector<nlohmann::json> v;
  std::stringstream ss(text);
  for (std::string l; std::getline(ss, l);) v.push_back(nlohmann::json::parse(l));
  return v;
}

void append(std::vector<uint8_t>& v, std::span<const uint8_t> b) { v.insert(v.end(), b.begin(), b.end()); }

}  // namespace

TEST(CliMavlinkDump, RawCaptureWithGarbageDecodesEveryFrameAndCountsTheRest) {
  std::vector<uint8_t> bytes{0x00, 0xFD, 0x13, 0x37};  // garbage, with a false start
  GpsInput g;
  g.lat = -353632610;
  g.lon = 1491652300;
  g.alt = 584.25f;
  g.fix_type = 3;
  g.yaw = 9000;
  append(bytes, encode(g, {2, 1, 191}).bytes());
  Statustext st;
  st.severity = 4;
  const std::string text = "orthonav: hint rejected";
  std::copy(text.begin(), text.end(), st.text.begin());
  auto bad = encode(st, {3, 1, 191});
  bad.data[12] ^= 0x01;  // corrupt: must be skipped and counted
  append(bytes, bad.bytes());
  append(bytes, encode(st, {4, 1, 191}).bytes());
  Heartbeat hb;
  hb.type = 18;
  hb.autopilot = 8;
  const auto v1 = encode_mavlink1(hb, {5, 1, 191});
  append(bytes, v1->bytes());
  const fs::path file = test_support::temp_dir(kTempRoot) / "dump.bin";
  std::ofstream(file, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));

  const CliResult r = run_cli("mavlink dump " + file.string());
  fs::remove(file);
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto js = lines(r.out);
  ASSERT_EQ(js.size(), 3u) << r.out;
  EXPECT_EQ(js[0]["name"], "GPS_INPUT");
  EXPECT_EQ(js[0]["msgid"], 232);
  EXPECT_EQ(js[0]["seq"], 2);
  EXPECT_EQ(js[0]["sysid"], 1);
  EXPECT_EQ(js[0]["compid"], 191);
  EXPECT_EQ(js[0]["signed"], false);
  EXPECT_FALSE(js[0].contains("t_us"));  // raw capture: no time stamps
  EXPECT_EQ(js[0]["fields"]["lat"], -353632610);
  EXPECT_EQ(js[0]["fields"]["alt"], 584.25);
  EXPECT_EQ(js[0]["fields"]["yaw"], 9000);
  EXPECT_EQ(js[1]["name"], "STATUSTEXT");
  EXPECT_EQ(js[1]["fields"]["text"], text);
  EXPECT_EQ(js[2]["name"], "HEARTBEAT");
  EXPECT_EQ(js[2]["mavlink_version"], 1);
  EXPECT_NE(r.err.find("3 messages"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("1 bad CRC"), std::string::npos) << r.err;
}

TEST(CliMavlinkDump, TlogKeepsTimestampsAndCountHonoursLimit) {
  std::vector<uint8_t> bytes;
  for (int i = 0; i < 10; ++i) {
    Attitude a;
    a.time_boot_ms = static_cast<uint32_t>(i * 20);
    a.roll = 0.5f;
    const auto s = tlog_stamp(1700000000000000ULL + static_cast<uint64_t>(i) * 20000);
    append(bytes, s);
    append(bytes, encode(a, {static_cast<uint8_t>(i), 1, 1}).bytes());
    if (i == 4) bytes.insert(bytes.end(), {0xDE, 0xAD});  // junk between records
  }
  const fs::path file = test_support::temp_dir(kTempRoot) / "dump.tlog";
  std::ofstream(file, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  CliResult r = run_cli("mavlink dump " + file.string());
  ASSERT_EQ(r.rc, 0) << r.err;
  auto js = lines(r.out);
  ASSERT_EQ(js.size(), 10u);
  EXPECT_EQ(js[0]["t_us"], 1700000000000000ULL);
  EXPECT_EQ(js[9]["t_us"], 1700000000180000ULL);
  EXPECT_EQ(js[3]["fields"]["roll"], 0.5);
  EXPECT_NE(r.err.find("2 garbage bytes"), std::string::npos) << r.err;
  r = run_cli("mavlink dump --count 4 " + file.string());
  EXPECT_EQ(lines(r.out).size(), 4u);
  fs::remove(file);
  r = run_cli("mavlink dump /nonexistent/file.tlog");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.err.find("neither a file nor a connection"), std::string::npos) << r.err;
}

TEST(CliRun, RefusesBadOptionsWithActionableMessages) {
  CliResult r = run_cli("run --fc bogus://x");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("tcp://HOST:PORT"), std::string::npos) << r.err;
  r = run_cli("run --fc tcp://127.0.0.1:5760 --gps-rate-hz 4");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.err.find("gps-rate-hz"), std::string::npos) << r.err;
  r = run_cli("run --fc tcp://127.0.0.1:5760 --init 46.7,10.2");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("LAT,LON,ALT_MSL"), std::string::npos) << r.err;
  r = run_cli("run --fc tcp://127.0.0.1:5760 --signing-key 1234");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("64 hex digits"), std::string::npos) << r.err;
  r = run_cli("run --fc tcp://127.0.0.1:5760 --tlog /nonexistent-dir/x.tlog");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("cannot create tlog"), std::string::npos) << r.err;
}

TEST(CliRun, TakesItsOptionsFromAConfigFile) {
  // The packaged, annotated example parses; the command line's --fc wins over its serial port.
  const std::string example = std::string(ORTHONAV_SOURCE_DIR) + "/packaging/orthonav.yaml";
  CliResult r = run_cli("run --config " + example + " --fc bogus://x");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("tcp://HOST:PORT"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("orthonav.yaml:"), std::string::npos) << "no complaint about the file: " << r.err;

  const fs::path cfg = test_support::temp_dir(kTempRoot) / "cli_cfg.yaml";
  std::ofstream(cfg) << "# a short flight with nobody listening\nfc: tcp://127.0.0.1:9\nduration-s: 1\nstatus-every-s: 0\n";
  r = run_cli("run --config " + cfg.string());
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(lines(r.out).size(), 1u) << "the final status line";
  EXPECT_NE(r.err.find("3 options applied"), std::string::npos) << r.err;
  r = run_cli("run --config " + cfg.string() + " --duration-s 0.5");
  EXPECT_NE(r.err.find("2 options applied, 1 given on the command line instead"), std::string::npos) << r.err;

  std::ofstream(cfg) << "fc: tcp://127.0.0.1:9\ngps-rate-hz: 4\n";
  r = run_cli("run --config " + cfg.string());
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find(cfg.string() + ":2:14: 'gps-rate-hz': "), std::string::npos) << r.err;

  std::ofstream(cfg) << "camera: v4l2:/dev/video0\n";
  r = run_cli("run --config " + cfg.string());
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("no autopilot connection"), std::string::npos) << r.err;
  fs::remove(cfg);
}

TEST(CliRun, RunsWithoutAnAutopilotAndStopsCleanlyAfterItsDuration) {
  // Nobody listens on this port: the link keeps retrying, nothing crashes, the status says so.
  const CliResult r = run_cli("run --fc tcp://127.0.0.1:9 --duration-s 1.5 --status-every-s 0");
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto js = lines(r.out);
  ASSERT_EQ(js.size(), 1u) << r.out;
  const auto& fc = js[0]["final_status"]["fc"];
  EXPECT_EQ(fc["link"]["connected"], false);
  EXPECT_GE(fc["link"]["open_failures"].get<int>(), 2);
  EXPECT_EQ(fc["gps_input"]["sent"], 0);
  EXPECT_GE(fc["gps_input"]["no_estimate"].get<int>(), 10);  // no start position yet: nothing sent
  EXPECT_NE(r.err.find("cannot connect to 127.0.0.1:9"), std::string::npos) << r.err;
}

// A sensor datasheet: the bundled one runs; a wrong one stops run and replay before they start, with
// the file's line and what to change.
TEST(CliRun, TakesASensorDatasheet) {
  const std::string bundled = std::string(ORTHONAV_SOURCE_DIR) + "/data/sensors/mems_default.yaml";
  CliResult r = run_cli("run --fc tcp://127.0.0.1:9 --duration-s 0.5 --status-every-s 0 --sensors " + bundled);
  EXPECT_EQ(r.rc, 0) << r.err;

  const fs::path dir = test_support::temp_dir(kTempRoot);
  const fs::path bad = dir / "sensors.yaml";
  std::ofstream(bad) << "imu:\n  gyro_noise_density_radps_per_rthz: 1e-4\nahrs:\n  heading_sigma_deg: 3\n";
  r = run_cli("run --fc tcp://127.0.0.1:9 --duration-s 0.5 --sensors " + bad.string());
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find(bad.string() + ":4:3: unknown key 'heading_sigma_deg' in ahrs"), std::string::npos) << r.err;
  r = run_cli("replay " + dir.string() + " --sensors " + bad.string());
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find(bad.string() + ":4:3: unknown key"), std::string::npos) << r.err;
}
