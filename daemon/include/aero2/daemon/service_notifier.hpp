// systemd notification (sd_notify): READY=1, STATUS=, WATCHDOG=1, STOPPING=1. Built against libsystemd
// when it is found (AERO2_HAVE_SYSTEMD), a no-op otherwise; also a no-op when not started by systemd
// ($NOTIFY_SOCKET unset). Called from the main thread only, never from the RT thread. Not real-time safe.
#pragma once

#include <chrono>
#include <string>

namespace aero2::daemon {

class ServiceNotifier {
 public:
  ServiceNotifier();

  void ready(const std::string& status);
  void status(const std::string& status);
  void watchdog();
  void stopping(const std::string& status);

  // The watchdog interval systemd expects (WatchdogSec), zero when there is none.
  std::chrono::microseconds watchdog_interval() const noexcept { return watchdog_; }
  bool built_with_systemd() const noexcept;

 private:
  std::chrono::microseconds watchdog_{0};
};

}  // namespace aero2::daemon
