// `orthonav doctor`: the autopilot-parameter rules on their own, then the real executable against
// the simulated ArduPlane: all green with a good set-up, a red item for each misconfiguration.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "service/doctor.hpp"
#include "sim/simulator.hpp"

namespace fs = std::filesystem;
using namespace orthonav::service;

namespace {

const std::string kCli = ORTHONAV_CLI;
const std::string kMap = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";
const std::string kRoute = std::string(ORTHONAV_SOURCE_DIR) + "/data/demo_route.csv";

std::map<std::string, float> good_params() {
  return {{"GPS1_TYPE", 14}, {"GPS2_TYPE", 0}, {"GPS1_DELAY_MS", 100}, {"GPS_AUTO_SWITCH", 1}, {"AHRS_EKF_TYPE", 3},
          {"EK3_SRC1_POSXY", 3}, {"EK3_SRC1_VELXY", 3}, {"EK3_SRC1_POSZ", 1}, {"SERIAL1_PROTOCOL", 2}, {"SERIAL1_BAUD", 57},
          {"SERIAL2_PROTOCOL", 2}, {"SERIAL2_BAUD", 921}};
}

const DoctorItem& item(const std::vector<DoctorItem>& items, const std::string& name) {
  for (const auto& i : items)
    if (i.name == name) return i;
  static const DoctorItem none{"(missing)", Verdict::kSkip};
  ADD_FAILURE() << "no item " << name;
  return none;
}

}  // namespace

TEST(DoctorParams, AWellSetUpAutopilotPasses) {
  const auto items = check_autopilot_params(good_params(), {0, 921600});
  for (const auto& i : items) EXPECT_EQ(i.verdict, Verdict::kPass) << i.name << ": " << i.detail;
  EXPECT_EQ(item(items, "SERIAL2").detail, "SERIAL2 MAVLink 2 at 921 (we open 921600)");
}

TEST(DoctorParams, EachMisconfigurationSaysHowToFixIt) {
  auto p = good_params();
  p["GPS1_TYPE"] = 2;
  auto i = item(check_autopilot_params(p, {0, std::nullopt}), "GPS1_TYPE");
  EXPECT_EQ(i.verdict, Verdict::kFail);
  EXPECT_EQ(i.detail, "2 (u-blox): GPS_INPUT with gps_id 0 is dropped");
  EXPECT_EQ(i.fix, "set GPS1_TYPE = 14 (MAVLink) and reboot the autopilot");

  p["GPS2_TYPE"] = 14;  // the integrator set GPS2 but we send as GPS1
  i = item(check_autopilot_params(p, {0, std::nullopt}), "GPS1_TYPE");
  EXPECT_NE(i.fix.find("--gps-id 1"), std::string::npos) << i.fix;
  EXPECT_EQ(item(check_autopilot_params(p, {1, std::nullopt}), "GPS2_TYPE").verdict, Verdict::kPass);

  p = good_params();
  p["GPS1_DELAY_MS"] = 250;
  p["EK3_SRC1_POSXY"] = 6;
  p["EK3_SRC1_POSZ"] = 3;
  const auto items = check_autopilot_params(p, {0, std::nullopt});
  EXPECT_EQ(item(items, "GPS1_DELAY_MS").verdict, Verdict::kWarn);
  EXPECT_EQ(item(items, "EK3_SRC1_POSXY").verdict, Verdict::kFail);
  EXPECT_EQ(item(items, "EK3_SRC1_POSXY").fix, "set EK3_SRC1_POSXY = 3");
  EXPECT_EQ(item(items, "EK3_SRC1_POSZ").verdict, Verdict::kWarn);

  p = good_params();
  p["GPS2_TYPE"] = 14;
  p["GPS_AUTO_SWITCH"] = 0;  // GPS2 is ours, but the autopilot never leaves GPS1
  EXPECT_EQ(item(check_autopilot_params(p, {1, std::nullopt}), "GPS_AUTO_SWITCH").verdict, Verdict::kFail);
  p["GPS_AUTO_SWITCH"] = 2;
  EXPECT_EQ(item(check_autopilot_params(p, {1, std::nullopt}), "GPS_AUTO_SWITCH").verdict, Verdict::kWarn);
}

TEST(DoctorParams, SerialPortBaudAndProtocol) {
  auto p = good_params();
  auto i = item(check_autopilot_params(p, {0, 115200}), "SERIALn");
  EXPECT_EQ(i.verdict, Verdict::kFail);
  EXPECT_EQ(i.detail, "no MAVLink port at 115200 baud: SERIAL1 MAVLink 2 at 57, SERIAL2 MAVLink 2 at 921");
  p["SERIAL2_PROTOCOL"] = 1;
  i = item(check_autopilot_params(p, {0, 921600}), "SERIALn");
  EXPECT_EQ(i.verdict, Verdict::kWarn) << i.detail;
  p.erase("SERIAL1_PROTOCOL");
  p["SERIAL2_PROTOCOL"] = 5;  // GPS
  EXPECT_EQ(item(check_autopilot_params(p, {0, 921600}), "SERIALn").verdict, Verdict::kFail);
}

TEST(DoctorParams, OlderFirmwareNamesAndUnansweredOnes) {
  std::map<std::string, float> old = {{"GPS_TYPE", 14}, {"GPS_DELAY_MS", 80}};
  const auto items = check_autopilot_params(old, {0, std::nullopt});
  EXPECT_EQ(item(items, "GPS_TYPE").verdict, Verdict::kPass);
  EXPECT_EQ(item(items, "GPS_DELAY_MS").verdict, Verdict::kPass);
  EXPECT_EQ(item(items, "EK3_SRC1_POSXY").verdict, Verdict::kFail) << "not answered is not a pass";
  EXPECT_EQ(item(check_autopilot_params({}, {0, std::nullopt}), "GPS1_TYPE").verdict, Verdict::kFail);
}

namespace {

int port_for(int k) { return 30000 + static_cast<int>(::getpid() % 3000) * 4 + k; }

struct DoctorRun {
  int rc = -1;
  nlohmann::json report;
  std::string err;
};

// autopilot-sim with `sim_args` and `orthonav doctor --json` against it, in `dir`.
DoctorRun doctor(const fs::path& dir, int port, const std::string& sim_args, const std::string& doctor_args) {
  std::ostringstream cmd;
  cmd << "cd " << dir.string() << " && (" << kCli << " autopilot-sim --map " << kMap << " --route " << kRoute
      << " --duration-s 15 --ground-elevation-m 1650 --listen tcp://127.0.0.1:" << port << " --out sim " << sim_args
      << " > sim.out 2> sim.err & SIM=$!; sleep 0.3; " << kCli << " doctor --json --fc tcp://127.0.0.1:" << port << " "
      << doctor_args << " > doctor.json 2> doctor.err; echo $? > rc; kill $SIM 2>/dev/null; wait $SIM; true)";
  DoctorRun r;
  EXPECT_EQ(std::system(cmd.str().c_str()), 0);
  std::ifstream(dir / "rc") >> r.rc;
  std::ifstream in(dir / "doctor.json");
  try {
    r.report = nlohmann::json::parse(in);
  } catch (const std::exception&) {
  }
  std::ifstream e(dir / "doctor.err");
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  return r;
}

std::map<std::string, std::string> verdicts(const nlohmann::json& report) {
  std::map<std::string, std::string> v;
  for (const auto& i : report.value("items", nlohmann::json::array())) {
    v[i["name"]] = i["verdict"];
    std::printf("  %s  %-18s %s%s\n", i["verdict"].get<std::string>().c_str(), i["name"].get<std::string>().c_str(),
                i["detail"].get<std::string>().c_str(), i.contains("fix") ? ("  [fix: " + i["fix"].get<std::string>() + "]").c_str() : "");
  }
  return v;
}

void thermal_zone(const fs::path& dir, int milli_c) {
  fs::create_directories(dir / "thermal_zone0");
  std::ofstream(dir / "thermal_zone0" / "type") << "cpu-thermal\n";
  std::ofstream(dir / "thermal_zone0" / "temp") << milli_c << "\n";
}

}  // namespace

TEST(DoctorCli, AllGreenAgainstAWellSetUpAutopilotThenRedForEachMisconfiguration) {
  const fs::path d = fs::temp_directory_path() / ("orthonav_doctor_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d / "green");
  fs::create_directories(d / "red");
  // A recorded camera at the default camera's size, played in real time (3 Hz).
  orthonav::sim::SimConfig sc;
  sc.map_path = kMap;
  sc.route_file = kRoute;
  sc.duration_s = 5.0;
  sc.out_dir = d / "camera";
  orthonav::sim::simulate(sc);
  thermal_zone(d / "sysfs_ok", 48000);
  thermal_zone(d / "sysfs_hot", 85000);

  std::ofstream(d / "green" / "orthonav.yaml") << "camera: dataset:" << (d / "camera").string() << "\nmap: " << kMap
                                               << "\nplan: " << kRoute << "\nground-elevation-m: 1650\nstate-file: "
                                               << (d / "green" / "state.json").string() << "\napi-port: " << port_for(2)
                                               << "\nthermal-source: sysfs:" << (d / "sysfs_ok").string() << "\n";
  const DoctorRun green = doctor(d / "green", port_for(0), "", "--config orthonav.yaml");
  std::printf("[doctor green]\n");
  const auto g = verdicts(green.report);
  EXPECT_EQ(green.rc, 0) << green.err;
  EXPECT_EQ(green.report.value("failed", -1), 0);
  EXPECT_EQ(green.report.value("warnings", -1), 0) << "all green";
  for (const char* name : {"config", "autopilot", "GPS1_TYPE", "GPS1_DELAY_MS", "EK3_SRC1_POSXY", "sensor streams",
                           "start position", "clock", "camera", "map", "terrain", "state file", "HTTP API", "thermal"})
    EXPECT_EQ(g.count(name) ? g.at(name) : "missing", "PASS") << name;

  // The autopilot set up wrong, a plan that leaves the map, a camera config for another size, a
  // state folder that does not exist, a held API port and a hot board.
  const fs::path plan = d / "red" / "long.csv";
  std::ofstream(plan) << "lat_deg,lon_deg\n46.7880,10.2360\n46.8600,10.2360\n";
  const int held = port_for(3);
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(held));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(::listen(s, 1), 0);
  const DoctorRun red = doctor(d / "red", port_for(1), "--param GPS1_TYPE=5 --param EK3_SRC1_POSXY=6 --param GPS1_DELAY_MS=250",
                         "--camera dataset:" + (d / "camera").string() + " --camera-config " + std::string(ORTHONAV_SOURCE_DIR) +
                             "/data/cameras/sim_1280x720.yaml --map " + kMap + " --plan " + plan.string() +
                             " --ground-elevation-m 1650 --state-file /nonexistent/orthonav/state.json --api-port " +
                             std::to_string(held) + " --thermal-source sysfs:" + (d / "sysfs_hot").string());
  ::close(s);
  std::printf("[doctor red]\n");
  const auto r = verdicts(red.report);
  EXPECT_EQ(red.rc, 1);
  for (const char* name : {"GPS1_TYPE", "EK3_SRC1_POSXY", "camera", "map", "state file", "HTTP API", "thermal"})
    EXPECT_EQ(r.count(name) ? r.at(name) : "missing", "FAIL") << name;
  EXPECT_EQ(r.count("GPS1_DELAY_MS") ? r.at("GPS1_DELAY_MS") : "", "WARN");
  for (const auto& i : red.report["items"])
    if (i["verdict"] == "FAIL") {
      EXPECT_FALSE(i.value("fix", "").empty()) << i["name"] << " says how to fix it";
    }

  // Nobody there: one red item, quickly.
  const auto t0 = std::chrono::steady_clock::now();
  std::ostringstream cmd;
  cmd << kCli << " doctor --json --fc tcp://127.0.0.1:9 --link-timeout-s 1 --api-port -1 --thermal-source none > "
      << (d / "none.json").string() << " 2>/dev/null";
  const int st = std::system(cmd.str().c_str());
  EXPECT_EQ(WEXITSTATUS(st), 1);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10.0);
  std::ifstream none(d / "none.json");
  const auto nj = nlohmann::json::parse(none);
  EXPECT_EQ(nj["items"][0]["name"], "autopilot");
  EXPECT_EQ(nj["items"][0]["verdict"], "FAIL");
  fs::remove_all(d);
}
