// `orthonav run` against an independent MAVLink implementation: node-mavlink (ArduPilot's JS
// library) plays the flight controller over UDP, TCP (with a 5 s outage) and a pseudo-terminal
// pair (the serial path: orthonav opens the pty slave as its serial port; a relay thread here moves
// the bytes between the pty master and the peer's TCP socket). The peer records what it receives; these tests assert on it. The peer's
// npm dependency is installed here with `npm ci` (tests/peer/package-lock.json). Without node on
// the PATH the tests skip with a message; with node, a failed install is a failure.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <atomic>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;

namespace {

const fs::path kPeerDir = fs::path(ORTHONAV_SOURCE_DIR) / "tests" / "peer";

std::string find_in_path(const std::string& exe) {
  const char* path = std::getenv("PATH");
  if (!path) return {};
  std::stringstream ss(path);
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    const fs::path p = fs::path(dir) / exe;
    if (!dir.empty() && ::access(p.c_str(), X_OK) == 0) return p.string();
  }
  return {};
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

// Installs the peer's node_modules once per package-lock.json content (serialised across the
// test processes ctest runs in parallel). Returns "" on success, else why not.
std::string ensure_peer_installed() {
  const int lock = ::open("/tmp/orthonav-peer-npm.lock", O_CREAT | O_RDWR | O_CLOEXEC, 0666);
  if (lock < 0 || ::flock(lock, LOCK_EX) != 0) return "cannot take the npm install lock";
  const std::string want = read_file(kPeerDir / "package-lock.json");
  const fs::path stamp = kPeerDir / "node_modules" / ".orthonav-installed-lock.json";
  std::string err;
  if (want.empty()) {
    err = "tests/peer/package-lock.json missing";
  } else if (read_file(stamp) != want || !fs::exists(kPeerDir / "node_modules" / "node-mavlink")) {
    const std::string cmd = "cd '" + kPeerDir.string() + "' && npm ci --no-audit --no-fund --loglevel=error > /tmp/orthonav-npm-ci.log 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      err = "npm ci in tests/peer failed (see /tmp/orthonav-npm-ci.log): " + read_file("/tmp/orthonav-npm-ci.log");
    } else {
      std::ofstream(stamp, std::ios::binary) << want;
    }
  }
  ::flock(lock, LOCK_UN);
  ::close(lock);
  return err;
}

// A child process with stdout/stderr in files; killed (by its pid) if still running at the end.
class Child {
 public:
  Child(std::vector<std::string> argv, const fs::path& out, const fs::path& err) : out_(out), err_(err) {
    std::vector<char*> args;
    for (auto& a : argv) args.push_back(a.data());
    args.push_back(nullptr);
    pid_ = ::fork();
    if (pid_ == 0) {
      const int o = ::open(out.c_str(), O_CREAT | O_TRUNC | O_WRONLY, 0644);
      const int e = ::open(err.c_str(), O_CREAT | O_TRUNC | O_WRONLY, 0644);
      ::dup2(o, 1);
      ::dup2(e, 2);
      if (argv[0].find('/') != std::string::npos) ::execv(args[0], args.data());
      else ::execvp(args[0], args.data());
      ::_exit(127);
    }
  }
  ~Child() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  // Exit code, or -1 if it did not exit in time.
  int wait(std::chrono::milliseconds limit) {
    const auto end = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < end) {
      int st = 0;
      const pid_t r = ::waitpid(pid_, &st, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      }
      std::this_thread::sleep_for(20ms);
    }
    return -1;
  }
  bool running() {
    if (exited_) return false;
    int st = 0;
    if (::waitpid(pid_, &st, WNOHANG) == pid_) {
      exited_ = true;
      return false;
    }
    return true;
  }
  void signal(int sig) { ::kill(pid_, sig); }
  std::string out() const { return read_file(out_); }
  std::string err() const { return read_file(err_); }

 private:
  pid_t pid_ = -1;
  bool exited_ = false;
  fs::path out_, err_;
};

// Copies bytes both ways between a pty master and a TCP connection to the peer, until stopped.
class PtyRelay {
 public:
  PtyRelay(int master, int port) : master_(master) {
    sock_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ok_ = ::connect(sock_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    if (ok_) thread_ = std::thread([this] { run(); });
  }
  ~PtyRelay() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    ::close(sock_);
  }
  bool ok() const { return ok_; }
  uint64_t bytes() const { return bytes_.load(); }

 private:
  void run() {
    char buf[4096];
    while (!stop_.load()) {
      pollfd p[2] = {{master_, POLLIN, 0}, {sock_, POLLIN, 0}};
      if (::poll(p, 2, 50) <= 0) continue;
      for (int i = 0; i < 2; ++i) {
        if (!(p[i].revents & (POLLIN | POLLHUP))) continue;
        const ssize_t n = ::read(p[i].fd, buf, sizeof buf);
        if (n <= 0) {
          if (i == 1) return;  // peer gone
          continue;            // pty slave not open yet / reopened
        }
        const int to = i == 0 ? sock_ : master_;
        for (ssize_t done = 0; done < n;) {
          const ssize_t w = ::write(to, buf + done, static_cast<std::size_t>(n - done));
          if (w <= 0) break;
          done += w;
        }
        bytes_ += static_cast<uint64_t>(n);
      }
    }
  }
  int master_, sock_ = -1;
  bool ok_ = false;
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> bytes_{0};
  std::thread thread_;
};

class PeerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    node_ = find_in_path("node");
    if (node_.empty() || find_in_path("npm").empty())
      GTEST_SKIP() << "node/npm not on PATH: the node-mavlink peer tests need Node.js (scripts/setup.sh installs it)";
    const std::string err = ensure_peer_installed();
    ASSERT_EQ(err, "");
    dir_ = fs::temp_directory_path() /
           ("orthonav_peer_" + std::to_string(::getpid()) + "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure() && !dir_.empty()) fs::remove_all(dir_);
  }

  std::unique_ptr<Child> start_peer(std::vector<std::string> extra) {
    std::vector<std::string> argv{node_, (kPeerDir / "fake_fc.mjs").string(), "--out", (dir_ / "verdict.json").string()};
    // As root (CI), the peer's clock readings get real-time priority too (below orthonav's GPS_INPUT
    // timer), so a loaded machine delaying node's event loop is not mistaken for a GPS_INPUT gap.
    if (::geteuid() == 0 && !find_in_path("chrt").empty()) argv.insert(argv.begin(), {"chrt", "-f", "5"});
    argv.insert(argv.end(), extra.begin(), extra.end());
    auto c = std::make_unique<Child>(argv, dir_ / "peer.out", dir_ / "peer.err");
    // Node needs a moment (on a loaded CI machine, seconds) before it listens.
    for (int i = 0; i < 300; ++i) {
      const std::string o = c->out();
      if (const auto p = o.find("PORT "); p != std::string::npos && o.find('\n', p) != std::string::npos) {
        port_ = std::stoi(o.substr(p + 5));
        return c;
      }
      if (!c->running()) break;
      std::this_thread::sleep_for(50ms);
    }
    ADD_FAILURE() << "peer did not start: " << c->err();
    return c;
  }

  std::unique_ptr<Child> start_orthonav(std::vector<std::string> extra) {
    std::vector<std::string> argv{ORTHONAV_CLI, "run", "--status-every-s", "1", "--tlog", (dir_ / "link.tlog").string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return std::make_unique<Child>(argv, dir_ / "orthonav.out", dir_ / "orthonav.err");
  }

  // Peer finishes by itself; then orthonav must still be running and stop cleanly on SIGTERM.
  json finish(Child& peer, Child& orthonav, double peer_duration_s) {
    const int prc = peer.wait(std::chrono::milliseconds(static_cast<int>(peer_duration_s * 1000) + 30000));
    EXPECT_EQ(prc, 0) << peer.err();
    EXPECT_TRUE(orthonav.running()) << "orthonav exited early:\n" << orthonav.err();
    orthonav.signal(SIGTERM);
    EXPECT_EQ(orthonav.wait(10s), 0) << orthonav.err();
    final_status_ = json();
    std::stringstream ss(orthonav.out());
    for (std::string line; std::getline(ss, line);)
      if (line.rfind("{\"final_status\"", 0) == 0) final_status_ = json::parse(line)["final_status"];
    EXPECT_FALSE(final_status_.is_null()) << "no final status line:\n" << orthonav.out();
    std::ifstream in(dir_ / "verdict.json");
    if (!in) {
      ADD_FAILURE() << "no verdict from the peer: " << peer.err();
      return json::object();
    }
    return json::parse(in);
  }

  std::string node_;
  fs::path dir_;
  int port_ = 0;
  json final_status_;
};

struct Gaps {
  std::size_t count = 0;
  double rate_hz = 0, max_gap_s = 0;
};

// GPS_INPUT arrivals (peer clock) inside [from, to).
Gaps gps_gaps(const json& v, double from, double to) {
  std::vector<double> t;
  for (const auto& g : v["gps_input"])
    if (g["t"].get<double>() >= from && g["t"].get<double>() < to) t.push_back(g["t"].get<double>());
  Gaps out;
  out.count = t.size();
  if (t.size() >= 2) {
    out.rate_hz = static_cast<double>(t.size() - 1) / (t.back() - t.front());
    for (std::size_t i = 1; i < t.size(); ++i) out.max_gap_s = std::max(out.max_gap_s, t[i] - t[i - 1]);
  }
  return out;
}

// The same gaps by orthonav's own send stamps (time_usec), for diagnosing a failure.
double sender_max_gap_s(const json& v, double from, double to) {
  double prev = -1, worst = 0;
  for (const auto& g : v["gps_input"]) {
    if (g["t"].get<double>() < from || g["t"].get<double>() >= to) continue;
    const double t = std::stod(g["time_usec"].get<std::string>()) * 1e-6;
    if (prev >= 0) worst = std::max(worst, t - prev);
    prev = t;
  }
  return worst;
}

int count_named(const json& v, const std::string& name) {
  int n = 0;
  for (const auto& x : v["named_value_float"]) n += x["name"] == name ? 1 : 0;
  return n;
}

// What the peer decoded must also be what an independent encoder produces, and the CRCs all pass.
void expect_wire_exact(const json& v) {
  EXPECT_GT(v["reserialize_checked"].get<int>(), 50);
  EXPECT_EQ(v["reserialize_mismatch"].get<int>(), 0) << v["mismatch_examples"].dump();
  EXPECT_EQ(v["invalid_packets"].get<int>(), 0);
  EXPECT_EQ(v["errors"].size(), 0u) << v["errors"].dump();
  for (const auto& [who, n] : v["senders"].items()) EXPECT_EQ(who, "1/191") << "unexpected sender";
}

// GPS week/ms in a GPS_INPUT against the peer's own wall clock at arrival.
void expect_gps_time_matches(const json& g) {
  const int64_t unix_ms = g["peer_unix_ms"].get<int64_t>();
  const int64_t gps_ms = unix_ms - 315964800000LL + 18000;
  const int64_t week = gps_ms / 604800000LL, ms = gps_ms % 604800000LL;
  EXPECT_EQ(g["time_week"].get<int64_t>(), week);
  EXPECT_NEAR(static_cast<double>(g["time_week_ms"].get<int64_t>()), static_cast<double>(ms), 500.0);
}

}  // namespace

TEST_F(PeerTest, UdpGpsInputTelemetryCommandsAndTlog) {
  const double duration = 8.0;
  auto peer = start_peer({"--transport", "udp", "--duration", "8", "--hint-at", "2.5"});
  ASSERT_GT(port_, 0);
  auto orth = start_orthonav({"--fc", "udpout://127.0.0.1:" + std::to_string(port_), "--gps-rate-hz", "10"});
  const json v = finish(*peer, *orth, duration);
  ASSERT_FALSE(v.empty());
  expect_wire_exact(v);

  // Initialised from the autopilot's GPS fix; GPS_INPUT at 10 Hz, no gap over 200 ms.
  ASSERT_GT(v["gps_input"].size(), 0u) << orth->err();
  const double first = v["gps_input"][0]["t"].get<double>();
  const Gaps g = gps_gaps(v, first, 1e9);
  EXPECT_GE(g.count, 50u);
  EXPECT_GE(g.rate_hz, 9.5);
  EXPECT_LE(g.rate_hz, 10.5);
  EXPECT_LT(g.max_gap_s, 0.200) << "by send stamps: " << sender_max_gap_s(v, first, 1e9);
  for (const auto& m : v["gps_input"]) {
    EXPECT_EQ(m["gps_id"], 0);
    EXPECT_EQ(m["fix_type"], 3);
    EXPECT_NEAR(m["lat"].get<double>(), 467000000.0, 300.0);  // within ~3 m of the fix (no motion)
    EXPECT_NEAR(m["lon"].get<double>(), 102000000.0, 300.0);
    EXPECT_NEAR(m["alt"].get<double>(), 2000.0, 1.0);  // metres MSL
    EXPECT_GT(m["hdop"].get<double>(), 0.0);
    EXPECT_GT(m["horiz_accuracy"].get<double>(), 5.0);
    EXPECT_LT(m["horiz_accuracy"].get<double>(), 50.0);
    EXPECT_GE(m["satellites_visible"].get<int>(), 6);
    EXPECT_EQ(m["yaw"], 0);
    const int flags = m["ignore_flags"].get<int>();
    EXPECT_EQ(flags & (1 | 2 | 8 | 64), 0) << "alt, hdop, horizontal velocity and accuracy must be sent";
  }
  expect_gps_time_matches(v["gps_input"][v["gps_input"].size() / 2]);

  // Telemetry at 1 Hz: three NAMED_VALUE_FLOATs per second, HEARTBEAT per second.
  for (const char* name : {"gps_conf", "gps_drift", "sat_match"}) {
    EXPECT_GE(count_named(v, name), 6) << name;
    EXPECT_LE(count_named(v, name), 10) << name;
  }
  for (const auto& x : v["named_value_float"]) {
    if (x["name"] == "gps_conf" && x["t"].get<double>() > first + 0.5) {
      // The filter's E5 mapping: HIGH while the start fix is recent, at worst MEDIUM within this run.
      EXPECT_GE(x["value"].get<double>(), 1.0);
      EXPECT_LE(x["value"].get<double>(), 2.0);
    }
    if (x["name"] == "sat_match") {
      EXPECT_EQ(x["value"].get<double>(), 0.0);  // no map: matching inactive
    }
  }
  ASSERT_GE(v["heartbeats"].size(), 6u);
  for (const auto& h : v["heartbeats"]) {
    EXPECT_EQ(h["type"], 18);       // MAV_TYPE_ONBOARD_CONTROLLER
    EXPECT_EQ(h["autopilot"], 8);   // MAV_AUTOPILOT_INVALID
    EXPECT_EQ(h["compid"], 191);
    EXPECT_EQ(h["sysid"], 1);       // adopted from the autopilot
  }

  // Commands: the good hint ACCEPTED, the bad one DENIED, another command to us UNSUPPORTED, the
  // one addressed to component 190 not answered.
  int accepted = 0, denied = 0, unsupported = 0, other = 0;
  for (const auto& a : v["acks"]) {
    EXPECT_EQ(a["target_system"], 1);
    EXPECT_EQ(a["target_component"], 1);
    if (a["command"] == 31010 && a["result"] == 0) ++accepted;
    else if (a["command"] == 31010 && a["result"] == 2) ++denied;
    else if (a["command"] == 176 && a["result"] == 3) ++unsupported;
    else ++other;
  }
  EXPECT_EQ(accepted, 1);
  EXPECT_EQ(denied, 1);
  EXPECT_EQ(unsupported, 1);
  EXPECT_EQ(other, 0);
  EXPECT_GE(v["timesync_replies"].get<int>(), 1);

  // STATUSTEXT with severities; the long one chunked.
  bool hint_info = false, hint_warn = false, chunked = false;
  for (const auto& s : v["statustext"]) {
    const std::string t = s["text"];
    if (t.find("hint accepted") != std::string::npos && s["severity"] == 6) hint_info = true;
    if (t.find("hint rejected") != std::string::npos && s["severity"] == 4) hint_warn = true;
    if (s["id"].get<int>() != 0) chunked = true;
  }
  EXPECT_TRUE(hint_info);
  EXPECT_TRUE(hint_warn);
  EXPECT_TRUE(chunked);

  // Streams requested with SET_MESSAGE_INTERVAL (the peer ACKs them).
  bool imu = false, att = false;
  for (const auto& r : v["interval_requests"]) {
    if (r["msgid"] == 105 && r["interval_us"] == 10000) imu = true;
    if (r["msgid"] == 30 && r["interval_us"] == 20000) att = true;
  }
  EXPECT_TRUE(imu);
  EXPECT_TRUE(att);

  // orthonav's own view: every counter visible, nothing dropped.
  const auto& fc = final_status_["fc"];
  // The peer sends GPS_RAW_INT with a 3D fix but no EKF_STATUS_REPORT: GLOBAL_POSITION_INT is not
  // trusted for the start (an autopilot without an origin reports 0, 0), the receiver's fix is.
  EXPECT_EQ(final_status_["estimator"]["init_source"], "autopilot GPS_RAW_INT");
  EXPECT_EQ(fc["parser"]["bad_crc"], 0);
  EXPECT_EQ(fc["gps_input"]["dropped_invalid"], 0);
  EXPECT_EQ(fc["gps_input"]["gaps_over_200ms"], 0);
  EXPECT_GT(fc["ingest"]["imu"].get<int>(), 200);
  EXPECT_EQ(fc["ingest"]["imu_msgid"], 27);  // the peer streams RAW_IMU
  EXPECT_EQ(fc["autopilot"]["seq_lost"], 0);
  EXPECT_EQ(fc["commands"]["hints_accepted"], 1);
  EXPECT_EQ(fc["commands"]["not_for_us"], 1);

  // The recording decodes with `orthonav mavlink dump`, both directions present.
  Child dump({ORTHONAV_CLI, "mavlink", "dump", (dir_ / "link.tlog").string()}, dir_ / "dump.out", dir_ / "dump.err");
  ASSERT_EQ(dump.wait(20s), 0) << dump.err();
  std::stringstream ss(dump.out());
  int lines = 0, gps_lines = 0, from_peer = 0;
  for (std::string line; std::getline(ss, line); ++lines) {
    const auto j = json::parse(line);
    ASSERT_TRUE(j.contains("t_us") && j.contains("fields") && j.contains("name")) << line;
    if (j["name"] == "GPS_INPUT") {
      ++gps_lines;
      EXPECT_TRUE(j["fields"]["alt"].is_number_float());
      EXPECT_TRUE(j["fields"]["lat"].is_number_integer());
    }
    if (j["compid"] == 1) ++from_peer;
  }
  EXPECT_GE(gps_lines, static_cast<int>(g.count));
  EXPECT_GT(from_peer, 300);
  EXPECT_NE(dump.err().find("0 bad CRC"), std::string::npos) << dump.err();
}

TEST_F(PeerTest, TcpLinkDropForFiveSecondsThenRestore) {
  const double duration = 15.0;
  auto peer = start_peer({"--transport", "tcp", "--duration", "15", "--drop-at", "4", "--drop-for", "5", "--hint-at", "0"});
  ASSERT_GT(port_, 0);
  auto orth = start_orthonav({"--fc", "tcp://127.0.0.1:" + std::to_string(port_)});
  const json v = finish(*peer, *orth, duration);
  ASSERT_FALSE(v.empty());
  expect_wire_exact(v);
  EXPECT_EQ(v["connections"], 2) << "orthonav did not reconnect";
  ASSERT_EQ(v["phases"].size(), 2u);
  const double drop = v["phases"][0]["t"].get<double>(), restore = v["phases"][1]["t"].get<double>();
  ASSERT_GT(v["gps_input"].size(), 0u);
  const double first = v["gps_input"][0]["t"].get<double>();
  const Gaps before = gps_gaps(v, first, drop);
  EXPECT_GE(before.count, 15u);
  EXPECT_LT(before.max_gap_s, 0.200) << "by send stamps: " << sender_max_gap_s(v, first, drop);
  double resumed = 1e9;
  for (const auto& m : v["gps_input"])
    if (m["t"].get<double>() > restore) {
      resumed = m["t"].get<double>();
      break;
    }
  EXPECT_LT(resumed - restore, 3.5) << "GPS_INPUT did not resume within 3.5 s of the peer coming back";
  const Gaps after = gps_gaps(v, resumed, 1e9);
  EXPECT_GE(after.count, 25u);
  EXPECT_GE(after.rate_hz, 9.5);
  EXPECT_LT(after.max_gap_s, 0.200) << "by send stamps: " << sender_max_gap_s(v, resumed, 1e9);
  // The drop and the recovery are in the log.
  const std::string log = orth->err();
  EXPECT_NE(log.find("lost (tcp 127.0.0.1"), std::string::npos) << log;
  EXPECT_NE(log.find("link restored"), std::string::npos) << log;
  EXPECT_NE(log.find("autopilot heartbeat lost"), std::string::npos) << log;
  EXPECT_NE(log.find("heartbeat back"), std::string::npos) << log;
  const auto& fc = final_status_["fc"];
  EXPECT_EQ(fc["link"]["connects"], 2);
  EXPECT_GE(fc["link"]["disconnects"].get<int>(), 1);  // the drop (and the peer exiting at the end)
  EXPECT_LE(fc["link"]["disconnects"].get<int>(), 2);
  EXPECT_GE(fc["link"]["open_failures"].get<int>(), 1);
  EXPECT_EQ(fc["autopilot"]["losses"], 1);
  EXPECT_GT(fc["gps_input"]["no_estimate"].get<int>(), 10);  // stale estimate while the IMU was gone: nothing sent
  EXPECT_EQ(fc["gps_input"]["dropped_invalid"], 0);
}

TEST_F(PeerTest, SerialOverPseudoTerminalWithExplicitInit) {
  int master = -1, slave = -1;
  char name[256] = {};
  termios raw{};
  ::cfmakeraw(&raw);
  ASSERT_EQ(::openpty(&master, &slave, name, &raw, nullptr), 0);
  ::fcntl(master, F_SETFD, FD_CLOEXEC);
  ::fcntl(slave, F_SETFD, FD_CLOEXEC);
  const double duration = 6.0;
  auto peer = start_peer({"--transport", "tcp", "--duration", "6", "--hint-at", "0"});
  ASSERT_GT(port_, 0);
  PtyRelay relay(master, port_);
  ASSERT_TRUE(relay.ok());
  auto orth = start_orthonav({"--fc", std::string("serial:") + name + ":921600", "--init", "46.7001,10.2002,2010"});
  const json v = finish(*peer, *orth, duration);
  ::close(slave);
  ::close(master);
  ASSERT_FALSE(v.empty());
  expect_wire_exact(v);
  EXPECT_GT(relay.bytes(), 10000u);
  ASSERT_GT(v["gps_input"].size(), 0u) << orth->err();
  const double first = v["gps_input"][0]["t"].get<double>();
  const Gaps g = gps_gaps(v, first, 1e9);
  EXPECT_GE(g.count, 30u);
  EXPECT_GE(g.rate_hz, 9.5);
  EXPECT_LE(g.rate_hz, 10.5);
  EXPECT_LT(g.max_gap_s, 0.200);
  const auto& m = v["gps_input"][v["gps_input"].size() - 1];
  EXPECT_NEAR(m["lat"].get<double>(), 467001000.0, 300.0);  // from --init, not the autopilot's 46.7
  EXPECT_NEAR(m["lon"].get<double>(), 102002000.0, 300.0);
  EXPECT_NEAR(m["alt"].get<double>(), 2000.0, 1.0);  // the autopilot's altitude replaces the --init one
  EXPECT_EQ(final_status_["estimator"]["init_source"], "--init");
  EXPECT_NE(final_status_["fc"]["link"]["endpoint"].get<std::string>().find("serial /dev/pts/"), std::string::npos);
  EXPECT_GE(count_named(v, "gps_conf"), 4);
  EXPECT_EQ(final_status_["fc"]["parser"]["bad_crc"], 0);
}
