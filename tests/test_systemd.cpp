// `orthonav run` under a Type=notify unit, with a test-owned NOTIFY_SOCKET standing in for systemd:
// READY once started, STATUS on every lifecycle transition, WATCHDOG pings at a third of the
// interval from the navigation thread, and no pings once that thread hangs (fault injection).
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

TEST(Systemd, ReadyStatusAndWatchdogThatStarvesWhenNavigationHangs) {
  const fs::path sock_path = fs::temp_directory_path() / ("orthonav_notify_" + std::to_string(::getpid()) + ".sock");
  fs::remove(sock_path);
  const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", sock_path.c_str());
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  timeval tv{0, 100000};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);

  const auto t0 = Clock::now();
  const pid_t pid = fork();
  if (pid == 0) {
    setenv("NOTIFY_SOCKET", sock_path.c_str(), 1);
    setenv("WATCHDOG_USEC", "300000", 1);  // 0.3 s: a ping every 0.1 s
    const std::string port = "udp://127.0.0.1:" + std::to_string(16000 + ::getpid() % 1000);
    execl(ORTHONAV_CLI, ORTHONAV_CLI, "run", "--fc", port.c_str(), "--duration-s", "3", "--status-every-s", "0",
          "--debug-hang-nav-after-s", "1.5", static_cast<char*>(nullptr));
    _exit(127);
  }
  struct Msg {
    double t_s;
    std::string text;
  };
  std::vector<Msg> msgs;
  while (std::chrono::duration<double>(Clock::now() - t0).count() < 4.5) {
    char buf[512];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n > 0) msgs.push_back({std::chrono::duration<double>(Clock::now() - t0).count(), std::string(buf, static_cast<size_t>(n))});
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ::close(fd);
  fs::remove(sock_path);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);

  double ready_t = -1, last_ping = -1, first_ping = -1;
  int pings = 0;
  bool wait_fc_status = false, stopping = false;
  for (const auto& m : msgs) {
    if (m.text == "READY=1" && ready_t < 0) ready_t = m.t_s;
    if (m.text == "WATCHDOG=1") {
      ++pings;
      if (first_ping < 0) first_ping = m.t_s;
      last_ping = m.t_s;
    }
    if (m.text.rfind("STATUS=WAIT_FC", 0) == 0) wait_fc_status = true;
    if (m.text == "STOPPING=1") stopping = true;
  }
  std::printf("[systemd] READY at %.2f s, %d watchdog pings from %.2f to %.2f s, %zu messages\n", ready_t, pings, first_ping,
              last_ping, msgs.size());
  ASSERT_GE(ready_t, 0.0) << "READY=1 never sent";
  EXPECT_TRUE(wait_fc_status) << "STATUS carries the lifecycle state";
  EXPECT_TRUE(stopping);
  EXPECT_GE(pings, 5) << "pinged at a third of WatchdogSec while navigating";
  // The hang starts 1.5 s after start(): pings stop within one ping interval of it, and never resume.
  EXPECT_LE(last_ping, ready_t + 1.5 + 0.25);
  EXPECT_GT(last_ping, ready_t + 1.0);
}
