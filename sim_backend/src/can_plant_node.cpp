#include "aero2/sim/can_plant_node.hpp"

#include <time.h>

#include <cerrno>
#include <cmath>
#include <memory>

namespace aero2::sim {

namespace {

constexpr long kNsPerS = 1'000'000'000;

timespec add_ns(timespec t, long ns) {
  t.tv_nsec += ns;
  while (t.tv_nsec >= kNsPerS) {
    t.tv_nsec -= kNsPerS;
    ++t.tv_sec;
  }
  return t;
}

bool before(const timespec& a, const timespec& b) {
  return a.tv_sec < b.tv_sec || (a.tv_sec == b.tv_sec && a.tv_nsec < b.tv_nsec);
}

}  // namespace

CanPlantNode::CanPlantNode(const hal::CanParams& can, const PlantParams& plant, const PlantState& initial)
    : can_(can), initial_(initial), plant_(plant), accept_(accepted_ids(can.map)) {
  reset_plant();
}

std::vector<canid_t> CanPlantNode::accepted_ids(const hal::CanFrameMap& map) {
  return {hal::wire_id(map, map.ids.command), hal::wire_id(map, map.ids.controller_heartbeat)};
}

void CanPlantNode::reset_plant() {
  plant_.reset(initial_, 0.0);
  time_s_ = 0.0;
  next_hb_s_ = 0.0;
  echo_ = 0xFF;
  voltage_ = 0.0;
  enabled_ = false;
  last_command_s_ = -1.0;
}

CanPlantNodeStats CanPlantNode::stats() const noexcept {
  return stats_.snapshot();
}

void CanPlantNode::send_measurement(hal::CanLink& link) {
  if (mute_.load(std::memory_order_relaxed)) return;
  hal::MeasurementFrame m;
  m.pitch_counts = plant_.encoder_counts();
  if (can_.plant.send_rate) m.pitch_rate_rad_s = plant_.state().rate_rad_s;
  m.command_echo = echo_;
  m.counter = meas_counter_;
  // The rolling counter counts frames that went out, so that a jump means a loss on the way. A frame the
  // link refuses (transmit queue full; a seqpacket peer holds at most net.unix.max_dgram_qlen records, 10 by
  // default) was never sent: the controller sees a missing period, not a jump.
  if (link.send(hal::encode_measurement(can_.map, m)) == hal::LinkStatus::ok) {
    ++meas_counter_;
    stats_.add(&CanPlantNodeStats::measurements);
  } else {
    stats_.add(&CanPlantNodeStats::tx_refused);
  }
}

void CanPlantNode::send_heartbeat(hal::CanLink& link, hal::NodeState state) {
  if (mute_.load(std::memory_order_relaxed)) return;
  (void)link.send(
      hal::encode_heartbeat(can_.map, /*from_plant=*/true, hal::HeartbeatFrame{state, hb_counter_++}));
}

void CanPlantNode::maybe_heartbeat(hal::CanLink& link) {
  if (time_s_ + 1e-9 >= next_hb_s_) {
    send_heartbeat(link, hal::NodeState::operational);
    next_hb_s_ = time_s_ + can_.heartbeat_period_s;
  }
}

void CanPlantNode::on_command(hal::CanLink& link, const hal::CommandFrame& c) {
  stats_.add(&CanPlantNodeStats::commands);
  const bool drive = c.amplifiers_enabled && controller_state_ != hal::NodeState::stopped;
  if (can_.timing == hal::CanTiming::lockstep) {
    plant_.advance(drive ? c.voltage : 0.0, can_.plant.period_s);
    time_s_ += can_.plant.period_s;
    echo_ = c.counter;
    send_measurement(link);
    maybe_heartbeat(link);
  } else {
    voltage_ = c.voltage;
    enabled_ = drive;
    echo_ = c.counter;
    last_command_s_ = time_s_;
    timed_out_ = false;
  }
}

void CanPlantNode::on_controller_heartbeat(hal::CanLink& link, const hal::HeartbeatFrame& h) {
  controller_state_ = h.state;
  if (h.state == hal::NodeState::boot_up) {
    // A controller (re)starts: a lockstep plant starts a new time base with it; either answers at once so
    // that the controller's configure() sees the plant without waiting a period.
    if (can_.timing == hal::CanTiming::lockstep) {
      reset_plant();
      stats_.add(&CanPlantNodeStats::resets);
    }
    send_heartbeat(link, hal::NodeState::operational);
    next_hb_s_ = time_s_ + can_.heartbeat_period_s;
    send_measurement(link);
  } else if (h.state != hal::NodeState::operational) {
    enabled_ = false;  // a controller that is not driving cannot keep the amplifiers on
    voltage_ = 0.0;
  }
}

bool CanPlantNode::handle_frames(hal::CanLink& link, End& end) {
  hal::ReceivedFrame rf;
  for (;;) {
    const hal::LinkStatus st = link.receive(rf);
    if (st == hal::LinkStatus::empty) return true;
    if (st == hal::LinkStatus::closed) {
      end = End::link_closed;
      return false;
    }
    if (st == hal::LinkStatus::malformed) {
      stats_.add(&CanPlantNodeStats::bad_frames);
      continue;
    }
    if (st != hal::LinkStatus::ok) {
      end = End::link_error;
      return false;
    }
    switch (hal::classify(can_.map, rf.frame)) {
      case hal::FrameKind::command: {
        hal::CommandFrame c;
        if (hal::decode_command(can_.map, rf.frame, c)) {
          on_command(link, c);
        } else {
          stats_.add(&CanPlantNodeStats::bad_frames);
        }
        break;
      }
      case hal::FrameKind::controller_heartbeat: {
        hal::HeartbeatFrame h;
        if (hal::decode_heartbeat(can_.map, rf.frame, h)) {
          on_controller_heartbeat(link, h);
        } else {
          stats_.add(&CanPlantNodeStats::bad_frames);
        }
        break;
      }
      default:
        break;
    }
  }
}

CanPlantNode::End CanPlantNode::serve(hal::CanLink& link, const std::atomic<bool>& stop) {
  return run(&link, nullptr, stop);
}

void CanPlantNode::serve(hal::SeqpacketListener& listener, const std::atomic<bool>& stop) {
  (void)run(nullptr, &listener, stop);
}

CanPlantNode::End CanPlantNode::run(hal::CanLink* fixed, hal::SeqpacketListener* listener,
                                    const std::atomic<bool>& stop) {
  std::unique_ptr<hal::CanLink> accepted;
  hal::CanLink* link = fixed;
  if (link != nullptr) stats_.add(&CanPlantNodeStats::sessions);
  End end = End::stopped;
  auto drop_link = [&]() {
    accepted.reset();
    link = nullptr;
    controller_state_ = hal::NodeState::pre_operational;
    enabled_ = false;
    voltage_ = 0.0;
  };
  auto try_accept = [&](int timeout_ms) {
    accepted = listener->accept(accept_, timeout_ms);
    if (accepted) {
      link = accepted.get();
      stats_.add(&CanPlantNodeStats::sessions);
    }
  };

  if (can_.timing == hal::CanTiming::lockstep) {
    while (!stop.load(std::memory_order_relaxed)) {
      if (link == nullptr) {
        if (listener == nullptr) return end;
        try_accept(100);
        continue;
      }
      const hal::LinkStatus ws = link->wait_readable(100);  // the timeout only bounds the stop check
      if (ws == hal::LinkStatus::error) {
        end = End::link_error;
      } else if (handle_frames(*link, end)) {
        continue;
      }
      if (listener == nullptr) return end;
      drop_link();
    }
  } else {
    const long period_ns = std::lround(can_.plant.period_s * 1e9);
    timespec next{};
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (!stop.load(std::memory_order_relaxed)) {
      if (link == nullptr && listener != nullptr) try_accept(0);
      if (link != nullptr && !handle_frames(*link, end)) {
        if (listener == nullptr) return end;
        drop_link();
      }
      // The drive's own watchdog: a controller that stopped sending leaves the plant at 0 V.
      if (!timed_out_ &&
          (last_command_s_ < 0.0 || time_s_ - last_command_s_ > can_.plant.command_timeout_s)) {
        timed_out_ = true;
        enabled_ = false;
        voltage_ = 0.0;
        stats_.add(&CanPlantNodeStats::command_timeouts);
      }
      plant_.advance(enabled_ ? voltage_ : 0.0, can_.plant.period_s);
      time_s_ += can_.plant.period_s;
      if (link != nullptr) {
        send_measurement(*link);
        maybe_heartbeat(*link);
      }
      next = add_ns(next, period_ns);
      timespec now{};
      clock_gettime(CLOCK_MONOTONIC, &now);
      if (before(add_ns(next, period_ns), now)) {
        // Late by more than a period: skip whole periods (the plant time stays on the wall clock's grid) and
        // count them, like cyclictest.
        while (before(next, now)) {
          next = add_ns(next, period_ns);
          plant_.advance(enabled_ ? voltage_ : 0.0, can_.plant.period_s);
          time_s_ += can_.plant.period_s;
          stats_.add(&CanPlantNodeStats::overruns);
        }
      }
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr) == EINTR) {
        if (stop.load(std::memory_order_relaxed)) break;
      }
    }
  }
  if (link != nullptr) send_heartbeat(*link, hal::NodeState::stopped);
  return End::stopped;
}

}  // namespace aero2::sim
