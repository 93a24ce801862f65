#include "aero2/daemon/loop_supervisor.hpp"

#include <algorithm>

namespace aero2::daemon {

LoopSupervisor::LoopSupervisor(std::chrono::microseconds watchdog, Clock::time_point start)
    : watchdog_(watchdog), last_ping_(start), last_status_(start) {}

std::chrono::milliseconds LoopSupervisor::poll_interval() const noexcept {
  auto ms = std::chrono::milliseconds(100);
  if (watchdog_.count() > 0) {
    ms = std::min(ms, std::chrono::duration_cast<std::chrono::milliseconds>(watchdog_ / 8));
    if (ms.count() < 1) ms = std::chrono::milliseconds(1);
  }
  return ms;
}

bool LoopSupervisor::ping_due(Clock::time_point now) const noexcept {
  return watchdog_.count() > 0 && now - last_ping_ >= watchdog_ / 4;
}

LoopSupervisor::Actions LoopSupervisor::observe(Clock::time_point now, std::uint64_t heartbeat, bool held) {
  Actions a;
  if (held || heartbeat != last_beat_) {
    // Healthy: held on purpose, or the heartbeat advances. Only then is systemd's watchdog fed.
    if (!held) stall_reported_ = false;
    if (ping_due(now)) {
      a.feed_watchdog = true;
      last_ping_ = now;
    }
    last_beat_ = heartbeat;
  } else if (!stall_reported_ && now - last_ping_ > kStallReport) {
    a.report_stall = true;
    stall_reported_ = true;
  }
  if (now - last_status_ >= kStatusInterval) {
    a.publish_status = true;
    last_status_ = now;
  }
  return a;
}

bool LoopSupervisor::feed_while_busy(Clock::time_point now, bool commissioning) {
  if (!commissioning || !ping_due(now)) return false;
  last_ping_ = now;
  return true;
}

}  // namespace aero2::daemon
