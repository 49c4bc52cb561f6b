// The systemd side of the appliance (S1): READY/STATUS/WATCHDOG through libsystemd's sd_notify when
// the service runs under a Type=notify unit, and log lines to the journal with their priorities.
// Outside systemd (no NOTIFY_SOCKET) every call does nothing.
#pragma once

#include <string>

namespace orthonav::service {

class SystemdNotifier {
 public:
  SystemdNotifier();
  bool active() const { return active_; }
  // The unit's WatchdogSec as set for us; 0 when no watchdog is expected.
  double watchdog_interval_s() const { return watchdog_s_; }
  void ready();
  void status(const std::string& text);
  void watchdog();
  void stopping();

 private:
  bool active_ = false;
  double watchdog_s_ = 0.0;
};

// Under systemd (JOURNAL_STREAM set on our stderr), send spdlog's lines to the journal with their
// priority instead of timestamped text. Returns true when it did.
bool log_to_journal_if_under_systemd();

}  // namespace orthonav::service
