// Transports and the self-healing link: connection strings, UDP listen/out, TCP reconnect after the
// server goes away, serial over a pseudo-terminal, frame-atomic non-blocking writes, tlog files.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pty.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <cstring>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>
#include <vector>

#include "link/connection.hpp"
#include "link/fd_util.hpp"
#include "link/link.hpp"
#include "link/serial_transport.hpp"
#include "link/tcp_transport.hpp"
#include "link/tlog_writer.hpp"
#include "link/udp_transport.hpp"
#include "mavlink/frame.hpp"
#include "mavlink/messages.hpp"
#include "mavlink/parser.hpp"
#include "mavlink/tlog_reader.hpp"

using namespace orthonav;
using namespace std::chrono_literals;

namespace {

mavlink::EncodedFrame heartbeat_frame(uint8_t seq) {
  mavlink::Heartbeat hb;
  hb.type = 1;
  hb.autopilot = 3;
  hb.mavlink_version = 3;
  return mavlink::encode(hb, {seq, 1, 1});
}

template <class Pred>
bool wait_for(Pred p, std::chrono::milliseconds limit) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (p()) return true;
    std::this_thread::sleep_for(10ms);
  }
  return p();
}

// A TCP server on 127.0.0.1 for the reconnect test.
class TestServer {
 public:
  explicit TestServer(int port = 0) { listen_on(port); }
  ~TestServer() { stop(); }
  void listen_on(int port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    const int one = 1;
    ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    EXPECT_EQ(::listen(fd_, 4), 0);
    socklen_t l = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &l);
    port_ = ntohs(a.sin_port);
  }
  int accept_one(int timeout_ms) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, timeout_ms) <= 0) return -1;
    return ::accept(fd_, nullptr, nullptr);
  }
  void stop() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  int port() const { return port_; }

 private:
  int fd_ = -1;
  int port_ = 0;
};

}  // namespace

TEST(LinkConnection, ParsesEveryFormAndExplainsBadOnes) {
  auto s = link::parse_connection("serial:/dev/ttyTHS1:921600");
  EXPECT_EQ(s.kind, link::ConnectionKind::kSerial);
  EXPECT_EQ(s.host, "/dev/ttyTHS1");
  EXPECT_EQ(s.port, 921600);
  EXPECT_FALSE(s.rtscts);
  EXPECT_TRUE(link::parse_connection("serial:/dev/ttyUSB0:57600:rtscts").rtscts);
  EXPECT_EQ(link::parse_connection("serial:/dev/ttyACM0").port, 115200);
  s = link::parse_connection("udp://127.0.0.1:14550");
  EXPECT_EQ(s.kind, link::ConnectionKind::kUdpListen);
  EXPECT_EQ(s.host, "127.0.0.1");
  EXPECT_EQ(s.port, 14550);
  EXPECT_EQ(link::parse_connection("udpin://0.0.0.0:14550").kind, link::ConnectionKind::kUdpListen);
  s = link::parse_connection("udpout://10.0.0.2:14551");
  EXPECT_EQ(s.kind, link::ConnectionKind::kUdpOut);
  EXPECT_EQ(s.port, 14551);
  s = link::parse_connection("tcp://[::1]:5760");
  EXPECT_EQ(s.kind, link::ConnectionKind::kTcp);
  EXPECT_EQ(s.host, "::1");
  EXPECT_EQ(s.port, 5760);

  for (const char* bad : {"serial:ttyS0", "serial:/dev/ttyS0:1234", "serial:/dev/ttyS0:abc", "udp://127.0.0.1",
                          "udp://:14550", "tcp://host:0", "tcp://host:70000", "tcp://host:12x", "http://x:1", ""}) {
    try {
      link::parse_connection(bad);
      ADD_FAILURE() << bad << " accepted";
    } catch (const std::invalid_argument& e) {
      // The message repeats the input and lists the accepted forms.
      EXPECT_NE(std::string(e.what()).find("udpout://HOST:PORT"), std::string::npos) << e.what();
    }
  }
}

TEST(LinkUdp, ListenRepliesToTheLatestSender) {
  link::UdpTransport server({"127.0.0.1", 0, true});
  ASSERT_EQ(server.open(), "");
  const int port = server.local_port();
  ASSERT_GT(port, 0);
  const auto hb = heartbeat_frame(1);
  // No peer known yet: writes are refused, not blocked.
  EXPECT_EQ(server.write(hb.bytes()).status, link::IoStatus::kWouldBlock);

  std::array<uint8_t, 512> buf;
  for (int round = 0; round < 2; ++round) {  // a second client on a new port is followed
    link::UdpTransport client({"127.0.0.1", port, false});
    ASSERT_EQ(client.open(), "");
    ASSERT_EQ(client.write(hb.bytes()).status, link::IoStatus::kOk);
    auto r = server.read(buf, 1000);
    ASSERT_EQ(r.status, link::IoStatus::kOk);
    EXPECT_EQ(r.bytes, hb.size);
    ASSERT_EQ(server.write(hb.bytes()).status, link::IoStatus::kOk);
    r = client.read(buf, 1000);
    ASSERT_EQ(r.status, link::IoStatus::kOk);
    EXPECT_EQ(r.bytes, hb.size);
  }
  EXPECT_EQ(server.read(buf, 20).status, link::IoStatus::kTimeout);
  link::UdpTransport clash({"127.0.0.1", port, true});
  EXPECT_NE(clash.open().find("cannot listen"), std::string::npos);
}

TEST(LinkTcp, ReconnectsAfterTheServerGoesAwayAndComesBack) {
  TestServer server;
  const int port = server.port();
  std::mutex m;
  std::vector<uint8_t> received;
  std::atomic<int> ups{0}, downs{0};
  link::LinkOptions opt;
  opt.backoff_initial = 50ms;
  opt.backoff_max = 200ms;
  link::Link lk(std::make_unique<link::TcpTransport>(link::TcpConfig{"127.0.0.1", port, 500}), opt,
                [&](std::span<const uint8_t> b, auto) {
                  std::lock_guard l(m);
                  received.insert(received.end(), b.begin(), b.end());
                },
                [&](bool up) { (up ? ups : downs)++; });
  EXPECT_EQ(lk.send(heartbeat_frame(0).bytes()), link::SendResult::kNotConnected);
  lk.start();
  int conn = server.accept_one(2000);
  ASSERT_GE(conn, 0);
  ASSERT_TRUE(wait_for([&] { return lk.connected(); }, 2s));
  const auto hb = heartbeat_frame(5);
  ASSERT_EQ(::write(conn, hb.data.data(), hb.size), static_cast<ssize_t>(hb.size));
  ASSERT_TRUE(wait_for([&] { std::lock_guard l(m); return received.size() == hb.size; }, 2s));
  ASSERT_EQ(lk.send(hb.bytes()), link::SendResult::kSent);
  std::array<uint8_t, 64> in;
  EXPECT_EQ(::read(conn, in.data(), in.size()), static_cast<ssize_t>(hb.size));

  // The server vanishes: connection closed and no one listening for a while.
  ::close(conn);
  server.stop();
  ASSERT_TRUE(wait_for([&] { return !lk.connected(); }, 2s));
  std::this_thread::sleep_for(600ms);
  EXPECT_GT(lk.stats().open_failures, 0u);
  EXPECT_EQ(lk.send(hb.bytes()), link::SendResult::kNotConnected);

  // And comes back on the same port.
  TestServer again(port);
  conn = again.accept_one(3000);
  ASSERT_GE(conn, 0);
  ASSERT_TRUE(wait_for([&] { return lk.connected(); }, 2s));
  EXPECT_EQ(lk.send(hb.bytes()), link::SendResult::kSent);
  EXPECT_EQ(::read(conn, in.data(), in.size()), static_cast<ssize_t>(hb.size));
  const auto st = lk.stats();
  EXPECT_EQ(st.connects, 2u);
  EXPECT_EQ(st.disconnects, 1u);
  EXPECT_GE(st.dropped_not_connected, 2u);
  EXPECT_TRUE(wait_for([&] { return ups.load() == 2; }, 1s));
  EXPECT_EQ(downs.load(), 1);
  lk.stop();
  ::close(conn);
}

TEST(LinkSerial, PseudoTerminalCarriesFramesBothWaysAndReportsHangup) {
  int master = -1, slave = -1;
  char name[256] = {};
  termios raw{};
  ::cfmakeraw(&raw);
  ASSERT_EQ(::openpty(&master, &slave, name, &raw, nullptr), 0);
  ::close(slave);  // the transport opens it by name, as it would /dev/ttyTHS1
  link::SerialTransport port({name, 921600, false});
  ASSERT_EQ(port.open(), "") << name;
  const auto hb = heartbeat_frame(9);
  ASSERT_EQ(::write(master, hb.data.data(), hb.size), static_cast<ssize_t>(hb.size));
  std::array<uint8_t, 512> buf;
  std::size_t got = 0;
  for (int i = 0; i < 20 && got < hb.size; ++i) {
    const auto r = port.read(std::span<uint8_t>(buf.data() + got, buf.size() - got), 100);
    if (r.status == link::IoStatus::kOk) got += r.bytes;
  }
  ASSERT_EQ(got, hb.size);
  EXPECT_EQ(std::memcmp(buf.data(), hb.data.data(), hb.size), 0);
  ASSERT_EQ(port.write(hb.bytes()).status, link::IoStatus::kOk);
  pollfd p{master, POLLIN, 0};
  ASSERT_EQ(::poll(&p, 1, 1000), 1);
  EXPECT_EQ(::read(master, buf.data(), buf.size()), static_cast<ssize_t>(hb.size));
  // The other end disappears (like a USB adapter pulled out).
  ::close(master);
  link::IoStatus st = link::IoStatus::kTimeout;
  for (int i = 0; i < 20 && st != link::IoStatus::kClosed; ++i) st = port.read(buf, 50).status;
  EXPECT_EQ(st, link::IoStatus::kClosed);
  EXPECT_NE(link::SerialTransport({"/dev/does-not-exist", 115200, false}).open().find("not present"), std::string::npos);
}

TEST(LinkStreamWriter, NeverSplitsAFrameWhenTheKernelBufferIsFull) {
  int sv[2];
  ASSERT_EQ(::socketpair(AF_UNIX, SOCK_STREAM, 0, sv), 0);
  const int small = 2048;
  ::setsockopt(sv[0], SOL_SOCKET, SO_SNDBUF, &small, sizeof small);
  ::fcntl(sv[0], F_SETFL, O_NONBLOCK);
  link::detail::StreamWriter w(true);
  mavlink::Parser parser;
  uint64_t frames_in = 0, ok = 0, blocked = 0;
  std::array<uint8_t, 256> buf;
  auto drain = [&] {
    for (;;) {
      pollfd p{sv[1], POLLIN, 0};
      if (::poll(&p, 1, 0) <= 0) break;
      const ssize_t n = ::read(sv[1], buf.data(), 100);  // read slowly, in odd pieces
      if (n <= 0) break;
      parser.push(std::span<const uint8_t>(buf.data(), static_cast<std::size_t>(n)), [&](const mavlink::Frame&) { ++frames_in; });
    }
  };
  for (int i = 0; i < 3000; ++i) {
    mavlink::GpsInput g;
    g.lat = 1 + i;
    g.yaw = 1;  // full-length payload
    const auto f = mavlink::encode(g, {static_cast<uint8_t>(i), 1, 191});
    const auto r = w.write(sv[0], f.bytes());
    if (r.status == link::IoStatus::kOk) ++ok;
    else if (r.status == link::IoStatus::kWouldBlock) ++blocked;
    else FAIL() << r.error;
    if (i % 50 == 0) drain();
  }
  while (w.pending()) {
    drain();
    w.flush(sv[0]);
  }
  drain();
  EXPECT_GT(blocked, 0u) << "the test did not fill the buffer";
  EXPECT_EQ(frames_in, ok);
  EXPECT_EQ(parser.counters().bad_crc, 0u);
  EXPECT_EQ(parser.counters().garbage_bytes, 0u);
  ::close(sv[0]);
  ::close(sv[1]);
}

TEST(LinkTlog, WriterProducesAFileTheReaderAndTimestampsAgreeOn) {
  const auto path = std::filesystem::temp_directory_path() / ("orthonav_test_" + std::to_string(::getpid()) + ".tlog");
  {
    link::TlogWriter w(path);
    std::vector<std::thread> threads;
    for (int t = 0; t < 2; ++t)
      threads.emplace_back([&, t] {
        for (int i = 0; i < 500; ++i) {
          const auto f = heartbeat_frame(static_cast<uint8_t>(i));
          EXPECT_TRUE(w.record(1700000000000000ULL + static_cast<uint64_t>(t * 1000 + i), f.bytes()));
        }
      });
    for (auto& th : threads) th.join();
    w.close();
    EXPECT_EQ(w.records(), 1000u);
    EXPECT_EQ(w.dropped(), 0u);
    EXPECT_FALSE(w.record(1, heartbeat_frame(0).bytes()));  // closed
  }
  std::ifstream in(path, std::ios::binary);
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), {});
  EXPECT_EQ(bytes.size(), 1000u * (8 + 21));
  mavlink::TlogReader r;
  uint64_t n = 0, min_t = UINT64_MAX, max_t = 0;
  r.push(bytes, [&](uint64_t t, const mavlink::Frame& f) {
    ++n;
    EXPECT_EQ(f.msgid, 0u);
    min_t = std::min(min_t, t);
    max_t = std::max(max_t, t);
  });
  EXPECT_EQ(n, 1000u);
  EXPECT_EQ(min_t, 1700000000000000ULL);
  EXPECT_EQ(max_t, 1700000000001499ULL);
  std::filesystem::remove(path);
  EXPECT_THROW(link::TlogWriter("/nonexistent-dir/x.tlog"), std::runtime_error);
}

TEST(LinkTlog, FullBufferDropsAndCountsInsteadOfBlocking) {
  const auto path = std::filesystem::temp_directory_path() / ("orthonav_small_" + std::to_string(::getpid()) + ".tlog");
  link::TlogWriter w(path, 64);  // room for two heartbeat records
  const auto f = heartbeat_frame(0);
  int accepted = 0;
  for (int i = 0; i < 10; ++i) accepted += w.record(1, f.bytes()) ? 1 : 0;
  EXPECT_GE(w.dropped(), 1u);
  EXPECT_EQ(static_cast<uint64_t>(accepted) + w.dropped(), 10u);
  w.close();
  std::filesystem::remove(path);
}
