#include "service/thermal.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <stdexcept>

namespace orthonav::service {

const char* to_string(ThermalLevel l) {
  switch (l) {
    case ThermalLevel::kNormal: return "normal";
    case ThermalLevel::kWarm: return "warm";
    case ThermalLevel::kHot: return "hot";
    case ThermalLevel::kCritical: return "critical";
  }
  return "?";
}

std::optional<ZoneTemp> ThermalReading::hottest() const {
  if (zones.empty()) return std::nullopt;
  return *std::max_element(zones.begin(), zones.end(), [](const auto& a, const auto& b) { return a.temp_c < b.temp_c; });
}

ThermalLevel ThermalPolicy::band(double c) const {
  if (c >= o_.critical_c) return ThermalLevel::kCritical;
  if (c >= o_.hot_c) return ThermalLevel::kHot;
  if (c >= o_.warm_c) return ThermalLevel::kWarm;
  return ThermalLevel::kNormal;
}

std::optional<ThermalTransition> ThermalPolicy::update(double t_s, std::optional<double> temp_c) {
  if (!temp_c || !std::isfinite(*temp_c)) return std::nullopt;  // the level holds; stale() tells
  last_c_ = temp_c;
  last_t_s_ = t_s;
  const ThermalLevel from = level_, b = band(*temp_c);
  if (b > level_) {
    level_ = b;  // hotter: throttle at once
  } else if (b < level_) {
    const double leave_below = level_ == ThermalLevel::kCritical ? o_.resume_below_c
                               : level_ == ThermalLevel::kHot    ? o_.hot_c - o_.hysteresis_c
                                                                 : o_.warm_c - o_.hysteresis_c;
    if (*temp_c < leave_below) level_ = b;
  }
  if (level_ == from) return std::nullopt;
  return ThermalTransition{from, level_, *temp_c};
}

namespace {

bool ignored(const std::string& name, const std::vector<std::string>& ignore) {
  std::string lower = name;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  return std::any_of(ignore.begin(), ignore.end(), [&](const std::string& i) { return lower.find(i) != std::string::npos; });
}

// A die between -40 C and 150 C; anything else is a sensor that is off or broken.
bool plausible(double c) { return std::isfinite(c) && c > -40.0 && c < 150.0; }

}  // namespace

ThermalReading read_sysfs_thermal(const std::string& dir, const std::vector<std::string>& ignore) {
  namespace fs = std::filesystem;
  ThermalReading r;
  std::error_code ec;
  std::vector<fs::path> zones;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
    if (it->path().filename().string().rfind("thermal_zone", 0) == 0) zones.push_back(it->path());
  std::sort(zones.begin(), zones.end());
  for (const auto& z : zones) {
    std::string type, temp;
    std::ifstream(z / "type") >> type;
    std::ifstream(z / "temp") >> temp;  // a zone whose driver is not ready fails to read: skipped
    if (type.empty()) type = z.filename().string();
    char* end = nullptr;
    const long milli = temp.empty() ? 0 : std::strtol(temp.c_str(), &end, 10);
    const double c = static_cast<double>(milli) / 1000.0;
    if (temp.empty() || *end != '\0' || !plausible(c) || ignored(type, ignore)) {
      ++r.rejected;
      continue;
    }
    r.zones.push_back({type, c});
  }
  return r;
}

ThermalReading parse_tegrastats_line(const std::string& line, const std::vector<std::string>& ignore) {
  static const std::regex field(R"(([A-Za-z][A-Za-z0-9_]*)@(-?[0-9]+(?:\.[0-9]+)?)C\b)");
  ThermalReading r;
  for (std::sregex_iterator it(line.begin(), line.end(), field), end; it != end; ++it) {
    const std::string name = (*it)[1];
    const double c = std::stod((*it)[2]);
    if (!plausible(c) || ignored(name, ignore)) {
      ++r.rejected;
      continue;
    }
    r.zones.push_back({name, c});
  }
  return r;
}

ThermalMonitor::ThermalMonitor(const std::string& source, Callback cb, double period_s)
    : source_(source), cb_(std::move(cb)), period_s_(period_s) {
  const auto colon = source.find(':');
  kind_ = source.substr(0, colon);
  arg_ = colon == std::string::npos ? "" : source.substr(colon + 1);
  if (kind_ == "sysfs") {
    if (arg_.empty()) arg_ = "/sys/class/thermal";
  } else if (kind_ == "tegrastats") {
    if (arg_.empty()) arg_ = "tegrastats --interval " + std::to_string(static_cast<int>(std::lround(period_s * 1000)));
  } else if (kind_ != "none") {
    throw std::invalid_argument("thermal source '" + source +
                                "' is not sysfs[:DIR], tegrastats[:COMMAND] or none");
  }
}

ThermalMonitor::~ThermalMonitor() { stop(); }

void ThermalMonitor::start() {
  if (kind_ == "none" || thread_.joinable()) return;
  stop_ = false;
  thread_ = std::thread([this] { kind_ == "sysfs" ? run_sysfs() : run_tegrastats(); });
}

void ThermalMonitor::stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void ThermalMonitor::run_sysfs() {
  const auto period = std::chrono::duration<double>(period_s_);
  auto next = std::chrono::steady_clock::now();
  while (!stop_) {
    cb_(read_sysfs_thermal(arg_));
    next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(period);
    while (!stop_ && std::chrono::steady_clock::now() < next) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

void ThermalMonitor::run_tegrastats() {
  // tegrastats runs until killed: a child of our own on a pipe, read with a timeout so stop() is prompt.
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    spdlog::error("thermal: cannot create a pipe for '{}'", arg_);
    return;
  }
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::setpgid(0, 0);  // its own group: stop() ends the shell and what it started
    ::dup2(fds[1], STDOUT_FILENO);
    ::execl("/bin/sh", "sh", "-c", arg_.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::close(fds[1]);
  if (pid < 0) {
    ::close(fds[0]);
    spdlog::error("thermal: cannot start '{}'", arg_);
    return;
  }
  std::string buf;
  char chunk[4096];
  while (!stop_) {
    pollfd p{fds[0], POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::read(fds[0], chunk, sizeof chunk);
    if (n <= 0) {
      spdlog::warn("thermal: '{}' ended; no more temperatures", arg_);
      break;
    }
    buf.append(chunk, static_cast<std::size_t>(n));
    for (std::size_t nl; (nl = buf.find('\n')) != std::string::npos; buf.erase(0, nl + 1))
      cb_(parse_tegrastats_line(buf.substr(0, nl)));
    if (buf.size() > 65536) buf.clear();  // no newline in 64 KiB: not tegrastats
  }
  ::close(fds[0]);
  ::kill(-pid, SIGTERM);
  ::waitpid(pid, nullptr, 0);
}

}  // namespace orthonav::service
