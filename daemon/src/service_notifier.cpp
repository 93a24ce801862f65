#include "aero2/daemon/service_notifier.hpp"

#ifdef AERO2_HAVE_SYSTEMD
#include <systemd/sd-daemon.h>
#endif

#include <cstdint>

namespace aero2::daemon {

ServiceNotifier::ServiceNotifier() {
#ifdef AERO2_HAVE_SYSTEMD
  std::uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0) watchdog_ = std::chrono::microseconds(usec);
#endif
}

bool ServiceNotifier::built_with_systemd() const noexcept {
#ifdef AERO2_HAVE_SYSTEMD
  return true;
#else
  return false;
#endif
}

void ServiceNotifier::ready([[maybe_unused]] const std::string& status) {
#ifdef AERO2_HAVE_SYSTEMD
  const std::string msg = "READY=1\nSTATUS=" + status;
  sd_notify(0, msg.c_str());
#endif
}

void ServiceNotifier::status([[maybe_unused]] const std::string& status) {
#ifdef AERO2_HAVE_SYSTEMD
  const std::string msg = "STATUS=" + status;
  sd_notify(0, msg.c_str());
#endif
}

void ServiceNotifier::watchdog() {
#ifdef AERO2_HAVE_SYSTEMD
  sd_notify(0, "WATCHDOG=1");
#endif
}

void ServiceNotifier::stopping([[maybe_unused]] const std::string& status) {
#ifdef AERO2_HAVE_SYSTEMD
  const std::string msg = "STOPPING=1\nSTATUS=" + status;
  sd_notify(0, msg.c_str());
#endif
}

}  // namespace aero2::daemon
