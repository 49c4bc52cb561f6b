#include "link/connection.hpp"

#include <charconv>
#include <stdexcept>

#include "link/serial_transport.hpp"
#include "link/tcp_transport.hpp"
#include "link/udp_transport.hpp"

namespace orthonav::link {

namespace {

constexpr const char* kForms =
    "expected serial:/dev/ttyXXX[:BAUD[:rtscts]], udp://ADDR:PORT (listen), udpout://HOST:PORT, tcp://HOST:PORT (connect) or tcpin://ADDR:PORT (listen)";

[[noreturn]] void fail(std::string_view text, const std::string& why) {
  throw std::invalid_argument("connection '" + std::string(text) + "': " + why + "; " + kForms);
}

int parse_int(std::string_view s, std::string_view text, const char* what) {
  int v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (r.ec != std::errc() || r.ptr != s.data() + s.size()) fail(text, std::string("bad ") + what + " '" + std::string(s) + "'");
  return v;
}

// "host:port" or "[v6addr]:port".
void parse_host_port(std::string_view hp, std::string_view text, ConnectionSpec& spec) {
  std::string_view host, port;
  if (!hp.empty() && hp.front() == '[') {
    const auto close = hp.find(']');
    if (close == std::string_view::npos || close + 1 >= hp.size() || hp[close + 1] != ':') fail(text, "bad [IPv6]:PORT");
    host = hp.substr(1, close - 1);
    port = hp.substr(close + 2);
  } else {
    const auto colon = hp.rfind(':');
    if (colon == std::string_view::npos) fail(text, "missing :PORT");
    host = hp.substr(0, colon);
    port = hp.substr(colon + 1);
  }
  if (host.empty()) fail(text, "missing host/address");
  spec.host = std::string(host);
  spec.port = parse_int(port, text, "port");
  if (spec.port < 1 || spec.port > 65535) fail(text, "port must be 1..65535");
}

}  // namespace

bool looks_like_connection(std::string_view t) {
  return t.starts_with("serial:") || t.starts_with("udp://") || t.starts_with("udpin://") ||
         t.starts_with("udpout://") || t.starts_with("tcp://") || t.starts_with("tcpin://");
}

ConnectionSpec parse_connection(std::string_view text) {
  ConnectionSpec spec;
  spec.text = std::string(text);
  if (text.starts_with("serial:")) {
    spec.kind = ConnectionKind::kSerial;
    std::string_view rest = text.substr(7);
    if (rest.starts_with("//")) rest.remove_prefix(2);
    if (rest.empty() || rest.front() != '/') fail(text, "serial device must be an absolute path like /dev/ttyTHS1");
    // Options after the path: ":BAUD" and ":rtscts"; the path itself has no ':'.
    const auto colon = rest.find(':');
    spec.host = std::string(rest.substr(0, colon));
    spec.port = 115200;
    if (colon != std::string_view::npos) {
      std::string_view opts = rest.substr(colon + 1);
      const auto c2 = opts.find(':');
      spec.port = parse_int(opts.substr(0, c2), text, "baud rate");
      if (c2 != std::string_view::npos) {
        if (opts.substr(c2 + 1) != "rtscts") fail(text, "unknown serial option '" + std::string(opts.substr(c2 + 1)) + "'");
        spec.rtscts = true;
      }
    }
    if (!is_supported_baud(spec.port))
      fail(text, "unsupported baud rate " + std::to_string(spec.port) +
                     " (use 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1500000 or 2000000)");
    return spec;
  }
  if (text.starts_with("udp://") || text.starts_with("udpin://")) {
    spec.kind = ConnectionKind::kUdpListen;
    parse_host_port(text.substr(text.find("//") + 2), text, spec);
    return spec;
  }
  if (text.starts_with("udpout://")) {
    spec.kind = ConnectionKind::kUdpOut;
    parse_host_port(text.substr(9), text, spec);
    return spec;
  }
  if (text.starts_with("tcp://")) {
    spec.kind = ConnectionKind::kTcp;
    parse_host_port(text.substr(6), text, spec);
    return spec;
  }
  if (text.starts_with("tcpin://")) {
    spec.kind = ConnectionKind::kTcpListen;
    parse_host_port(text.substr(8), text, spec);
    return spec;
  }
  fail(text, "unknown scheme");
}

std::unique_ptr<Transport> make_transport(const ConnectionSpec& spec) {
  switch (spec.kind) {
    case ConnectionKind::kSerial: return std::make_unique<SerialTransport>(SerialConfig{spec.host, spec.port, spec.rtscts});
    case ConnectionKind::kUdpListen: return std::make_unique<UdpTransport>(UdpConfig{spec.host, spec.port, true});
    case ConnectionKind::kUdpOut: return std::make_unique<UdpTransport>(UdpConfig{spec.host, spec.port, false});
    case ConnectionKind::kTcp: return std::make_unique<TcpTransport>(TcpConfig{spec.host, spec.port, 2000});
    case ConnectionKind::kTcpListen: return std::make_unique<TcpTransport>(TcpConfig{spec.host, spec.port, 500, true});
  }
  throw std::invalid_argument("unknown connection kind");
}

}  // namespace orthonav::link
