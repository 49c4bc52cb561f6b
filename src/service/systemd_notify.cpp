#include "service/systemd_notify.hpp"

#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/spdlog.h>
#include <systemd/sd-daemon.h>

#include <cstdlib>

namespace orthonav::service {

SystemdNotifier::SystemdNotifier() {
  active_ = std::getenv("NOTIFY_SOCKET") != nullptr;
  uint64_t usec = 0;
  if (active_ && sd_watchdog_enabled(0, &usec) > 0) watchdog_s_ = static_cast<double>(usec) * 1e-6;
}

void SystemdNotifier::ready() {
  if (active_) sd_notify(0, "READY=1");
}

void SystemdNotifier::status(const std::string& text) {
  if (active_) sd_notify(0, ("STATUS=" + text).c_str());
}

void SystemdNotifier::watchdog() {
  if (active_ && watchdog_s_ > 0) sd_notify(0, "WATCHDOG=1");
}

void SystemdNotifier::stopping() {
  if (active_) sd_notify(0, "STOPPING=1");
}

bool log_to_journal_if_under_systemd() {
  if (!std::getenv("JOURNAL_STREAM")) return false;
  auto logger = std::make_shared<spdlog::logger>("orthonav", std::make_shared<spdlog::sinks::systemd_sink_mt>("orthonav"));
  logger->set_level(spdlog::default_logger()->level());
  spdlog::set_default_logger(logger);
  return true;
}

}  // namespace orthonav::service
