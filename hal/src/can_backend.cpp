#include "aero2/hal/can_backend.hpp"

#include <fcntl.h>
#include <linux/can/error.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>

namespace aero2::hal {

namespace {

std::int64_t clock_ns(clockid_t id) noexcept {
  timespec ts{};
  clock_gettime(id, &ts);  // vDSO: no syscall on the RT thread
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

const char* errno_text(int err) noexcept {
  const char* d = strerrordesc_np(err);  // a static table: real-time safe, unlike strerror's buffer
  return d != nullptr ? d : "unknown error";
}

std::vector<canid_t> controller_side_ids(const CanFrameMap& map) {
  return {wire_id(map, map.ids.measurement), wire_id(map, map.ids.plant_heartbeat)};
}

}  // namespace

CanBackend::CanBackend(const CanParams& params, double base_period_s)
    : params_(params), base_period_s_(base_period_s) {
  // The voltage range was checked against the loop's clamp when the file was read; here only the ids.
  const std::string problem = check_frame_map(params_.map, 0.0);
  if (!problem.empty()) throw Error("can: frame map: " + problem);
  if (!(base_period_s_ > 0.0)) throw Error("can: the base period must be > 0");
}

CanBackend::CanBackend(const CanParams& params, double base_period_s, std::unique_ptr<CanLink> link)
    : CanBackend(params, base_period_s) {
  link_ = std::move(link);
  injected_link_ = link_ != nullptr;
}

CanBackend::~CanBackend() {
  cleanup();
}

std::unique_ptr<CanLink> CanBackend::open_link() const {
  const auto ids = controller_side_ids(params_.map);
  const CanLinkParams& l = params_.link;
  try {
    if (l.kind == CanLinkKind::socketcan) return SocketCanLink::open(l.interface, ids);
    if (l.seqpacket_fd >= 0) {
      // dup: the inherited fd stays valid for a later configure() after cleanup().
      const int fd = ::fcntl(l.seqpacket_fd, F_DUPFD_CLOEXEC, 0);
      if (fd < 0) {
        throw CanLinkError("can: seqpacket_fd " + std::to_string(l.seqpacket_fd) +
                           " is not open: " + errno_text(errno));
      }
      return SeqpacketLink::adopt(fd, ids, "seqpacket fd " + std::to_string(l.seqpacket_fd));
    }
    return SeqpacketLink::connect(l.seqpacket_path, ids, l.connect_timeout_ms);
  } catch (const CanLinkError& e) {
    throw Error(e.what());
  }
}

std::string CanBackend::link_description() const {
  return link_ ? link_->describe() : "";
}

void CanBackend::send_heartbeat(NodeState state) noexcept {
  if (!link_) return;
  (void)link_->send(
      encode_heartbeat(params_.map, /*from_plant=*/false, HeartbeatFrame{state, hb_counter_++}));
}

void CanBackend::configure() {
  // After a lost plant the old link is dead (closed, or its peer restarted): open a fresh one, unless the
  // caller handed us the link.
  if (latched_ && !injected_link_) link_.reset();
  if (!link_) link_ = open_link();
  fault_.clear();
  latched_ = false;
  enabled_ = false;
  awaiting_answer_ = false;
  have_counter_ = false;
  resync_ = true;
  cmd_counter_ = 0xFF;
  busy_run_ = 0;
  ticks_since_meas_ = 0;
  next_hb_s_ = 0.0;

  // Stale frames from before this session say nothing about the plant now.
  ReceivedFrame rf;
  while (link_->receive(rf) == LinkStatus::ok) {
  }

  // The handshake: our boot-up heartbeat asks the plant to answer with its heartbeat and a measurement (a
  // lockstep plant also resets to its initial state and time 0). Repeated while waiting, in case the plant
  // node came up after our first one.
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  const auto deadline = start + std::chrono::milliseconds(params_.link.connect_timeout_ms);
  auto next_boot = start;
  bool have_meas = false;
  bool have_hb = false;
  std::uint64_t frames = 0;
  while (!(have_meas && have_hb)) {
    const auto now = Clock::now();
    if (now >= deadline) {
      throw Error(
          "can: no plant answered on " + link_description() + " within " +
          std::to_string(params_.link.connect_timeout_ms) + " ms (" + std::to_string(frames) +
          " frames seen; need a measurement and an operational heartbeat): is aero2-plant or the I/O node "
          "running with the same can: frame map?");
    }
    if (now >= next_boot) {
      send_heartbeat(NodeState::boot_up);
      next_boot = now + std::chrono::milliseconds(250);
    }
    const auto wait_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(std::min(deadline, next_boot) - now);
    const LinkStatus ws = link_->wait_readable(static_cast<int>(wait_ms.count()) + 1);
    if (ws == LinkStatus::closed)
      throw Error("can: the plant closed the link " + link_description() + " during the handshake");
    if (ws == LinkStatus::error) {
      throw Error(std::string("can: waiting on ") + link_->describe() +
                  " failed: " + errno_text(link_->last_error()));
    }
    for (;;) {
      const LinkStatus st = link_->receive(rf);
      if (st == LinkStatus::empty) break;
      if (st == LinkStatus::closed)
        throw Error("can: the plant closed the link " + link_description() + " during the handshake");
      if (st == LinkStatus::malformed) {
        throw Error("can: " + link_description() + " carries records that are not 16-byte can_frames");
      }
      if (st == LinkStatus::error) {
        throw Error(std::string("can: receive on ") + link_->describe() +
                    " failed: " + errno_text(link_->last_error()));
      }
      ++frames;
      const FrameKind kind = classify(params_.map, rf.frame);
      if (kind == FrameKind::measurement) {
        if (!decode_measurement(params_.map, rf.frame, newest_)) {
          throw Error("can: measurement frame with DLC " + std::to_string(rf.frame.len) +
                      " (expected 8): the plant uses another frame map");
        }
        newest_rx_ns_ = rf.rx_time_ns;
        have_meas = true;
      } else if (kind == FrameKind::plant_heartbeat) {
        HeartbeatFrame hb;
        if (!decode_heartbeat(params_.map, rf.frame, hb)) {
          throw Error("can: heartbeat frame with DLC " + std::to_string(rf.frame.len) + " (expected 8)");
        }
        if (hb.state == NodeState::stopped) {
          throw Error("can: the plant on " + link_description() + " reports state stopped");
        }
        have_hb = hb.state == NodeState::operational;
      }
    }
  }
  // Realtime: hold the drive at 0 V, amplifiers off, until activate(). (Lockstep sends nothing here: every
  // command would advance the plant, and the loop's first write() is tick 0's.)
  zero_sent_ = false;
  if (params_.timing == CanTiming::realtime) {
    zero_sent_ =
        link_->send(encode_command(params_.map, CommandFrame{0.0, false, ++cmd_counter_})) == LinkStatus::ok;
  }
  send_heartbeat(NodeState::pre_operational);
  configured_ = true;
}

void CanBackend::activate() {
  if (!configured_) throw Error("can: activate() before configure()");
  enabled_ = true;
  resync_ = true;
  zero_sent_ = false;
  stats_.store(&CanBackendStats::max_age_ns, 0);
  stats_.store(&CanBackendStats::max_wait_ns, 0);
  send_heartbeat(NodeState::operational);
}

IoStatus CanBackend::trip(FaultCode code) noexcept {
  fault_.code = code;
  latched_ = true;
  return IoStatus::fault;
}

IoStatus CanBackend::lost(FaultCode code, const char* what) noexcept {
  const double ms = static_cast<double>(clock_ns(CLOCK_REALTIME) - newest_rx_ns_) * 1e-6;
  fault_.set(code, "can: lost plant on %s: %s (%u ticks, %.1f ms since the last measurement #%u)",
             link_->describe(), what, ticks_since_meas_, ms, static_cast<unsigned>(newest_.counter));
  latched_ = true;
  return IoStatus::fault;
}

CanBackend::DrainResult CanBackend::drain(double now_s, bool& answered) noexcept {
  ReceivedFrame rf;
  for (;;) {
    const LinkStatus st = link_->receive(rf);
    switch (st) {
      case LinkStatus::ok:
        break;
      case LinkStatus::empty:
        return DrainResult::ok;
      case LinkStatus::closed:
        (void)lost(FaultCode::device_lost, "the plant closed the link");
        return DrainResult::fault;
      case LinkStatus::malformed:
        fault_.set(FaultCode::device_error, "can: %s carries a record that is not a 16-byte can_frame",
                   link_->describe());
        (void)trip(FaultCode::device_error);
        return DrainResult::fault;
      case LinkStatus::busy:
      case LinkStatus::error:
        fault_.set(FaultCode::device_error, "can: receive on %s failed: %s", link_->describe(),
                   errno_text(link_->last_error()));
        (void)trip(FaultCode::device_error);
        return DrainResult::fault;
    }
    if ((rf.frame.can_id & CAN_ERR_FLAG) != 0) {
      stats_.add(&CanBackendStats::error_frames);
      if ((rf.frame.can_id & CAN_ERR_BUSOFF) != 0) {
        fault_.set(FaultCode::device_error, "can: %s is bus-off: check wiring, termination and bit rate",
                   link_->describe());
        (void)trip(FaultCode::device_error);
        return DrainResult::fault;
      }
      continue;
    }
    const FrameKind kind = classify(params_.map, rf.frame);
    if (kind == FrameKind::measurement) {
      MeasurementFrame m;
      if (!decode_measurement(params_.map, rf.frame, m)) {
        fault_.set(FaultCode::device_error,
                   "can: measurement frame with DLC %u on %s (expected 8): frame map mismatch",
                   static_cast<unsigned>(rf.frame.len), link_->describe());
        (void)trip(FaultCode::device_error);
        return DrainResult::fault;
      }
      if (have_counter_ && !resync_ && m.counter != static_cast<std::uint8_t>(meas_counter_ + 1)) {
        char what[96];
        std::snprintf(what, sizeof what, "measurement counter jumped from %u to %u (%u frames lost)",
                      static_cast<unsigned>(meas_counter_), static_cast<unsigned>(m.counter),
                      static_cast<unsigned>(static_cast<std::uint8_t>(m.counter - meas_counter_ - 1)));
        (void)lost(FaultCode::device_lost, what);
        return DrainResult::fault;
      }
      have_counter_ = true;
      meas_counter_ = m.counter;
      newest_ = m;
      newest_rx_ns_ = rf.rx_time_ns;
      ticks_since_meas_ = 0;
      stats_.add(&CanBackendStats::measurements);
      if (awaiting_answer_ && m.command_echo == cmd_counter_) answered = true;
    } else if (kind == FrameKind::plant_heartbeat) {
      HeartbeatFrame hb;
      if (!decode_heartbeat(params_.map, rf.frame, hb)) continue;  // a short heartbeat is only a missed beat
      stats_.add(&CanBackendStats::plant_heartbeats);
      last_plant_hb_s_ = now_s;
      if (hb.state == NodeState::stopped) {
        (void)lost(FaultCode::device_lost, "the plant node reports state stopped");
        return DrainResult::fault;
      }
      if (hb.state == NodeState::boot_up && enabled_) {
        (void)lost(FaultCode::device_lost, "the plant node restarted (boot-up heartbeat)");
        return DrainResult::fault;
      }
    }
  }
}

IoStatus CanBackend::read(double now_s, Measurement& out) noexcept {
  if (!link_ || !configured_) {
    fill(now_s, out);
    if (!latched_) fault_.set(FaultCode::device_error, "can: read() before configure()");
    return trip(fault_.code);
  }
  if (latched_) {
    fill(now_s, out);
    return IoStatus::fault;
  }
  if (resync_) last_plant_hb_s_ = now_s;  // queued heartbeats are drained below; time starts now
  last_now_s_ = now_s;

  // Counted before the drain so that a fault raised in it reports this tick; a fresh measurement resets it.
  ++ticks_since_meas_;
  bool answered = false;
  if (drain(now_s, answered) == DrainResult::fault) {
    fill(now_s, out);
    return IoStatus::fault;
  }
  if (params_.timing == CanTiming::lockstep && awaiting_answer_ && !answered) {
    const std::int64_t start = clock_ns(CLOCK_MONOTONIC);
    const std::int64_t deadline = start + static_cast<std::int64_t>(params_.lockstep_timeout_ms) * 1'000'000;
    while (!answered) {
      const std::int64_t left = deadline - clock_ns(CLOCK_MONOTONIC);
      if (left <= 0) {
        char what[80];
        std::snprintf(what, sizeof what, "no answer to command #%u within %d ms",
                      static_cast<unsigned>(cmd_counter_), params_.lockstep_timeout_ms);
        (void)lost(FaultCode::device_lost, what);
        fill(now_s, out);
        return IoStatus::fault;
      }
      const LinkStatus ws = link_->wait_readable(static_cast<int>((left + 999'999) / 1'000'000));
      if (ws == LinkStatus::error) {
        fault_.set(FaultCode::device_error, "can: waiting on %s failed: %s", link_->describe(),
                   errno_text(link_->last_error()));
        fill(now_s, out);
        return trip(FaultCode::device_error);
      }
      // closed: the drain reads the end of the link and reports it.
      if (drain(now_s, answered) == DrainResult::fault) {
        fill(now_s, out);
        return IoStatus::fault;
      }
    }
    stats_.raise_max(&CanBackendStats::max_wait_ns, clock_ns(CLOCK_MONOTONIC) - start);
  }
  if (answered) awaiting_answer_ = false;
  resync_ = false;

  stats_.store(&CanBackendStats::ticks_since_measurement, ticks_since_meas_);
  if (params_.timing == CanTiming::realtime &&
      ticks_since_meas_ >= static_cast<std::uint32_t>(params_.lost_plant_ticks)) {
    (void)lost(FaultCode::device_lost, "no measurement");
    fill(now_s, out);
    return IoStatus::fault;
  }
  if (now_s - last_plant_hb_s_ > params_.heartbeat_timeout_s) {
    char what[64];
    std::snprintf(what, sizeof what, "no plant heartbeat for %.0f ms", (now_s - last_plant_hb_s_) * 1e3);
    (void)lost(FaultCode::device_lost, what);
    fill(now_s, out);
    return IoStatus::fault;
  }
  const std::int64_t age = clock_ns(CLOCK_REALTIME) - newest_rx_ns_;
  stats_.store(&CanBackendStats::last_age_ns, age);
  stats_.raise_max(&CanBackendStats::max_age_ns, age);
  fill(now_s, out);
  return IoStatus::ok;
}

void CanBackend::fill(double now_s, Measurement& out) const noexcept {
  out.time_s = now_s;
  out.pitch_counts = newest_.pitch_counts;
  out.pitch_rad = counts_to_rad(params_.map, newest_.pitch_counts);
  out.pitch_rate_rad_s = newest_.pitch_rate_rad_s ? *newest_.pitch_rate_rad_s : kNotAvailable;
  out.truth_pitch_rad = kNotAvailable;  // a remote plant reports only what a bench would
  out.motor_current_a = {kNotAvailable, kNotAvailable};
}

IoStatus CanBackend::write(const Command& command) noexcept {
  if (!link_ || !configured_) {
    if (!latched_) fault_.set(FaultCode::device_error, "can: write() before configure()");
    return trip(fault_.code);
  }
  if (latched_) return IoStatus::fault;
  if (!std::isfinite(command.voltage)) {
    fault_.set(FaultCode::invalid_command, "can: non-finite voltage command");
    (void)link_->send(encode_command(params_.map, CommandFrame{0.0, false, ++cmd_counter_}));
    return trip(FaultCode::invalid_command);
  }
  const CommandFrame c{enabled_ ? command.voltage : 0.0, enabled_,
                       static_cast<std::uint8_t>(cmd_counter_ + 1)};
  const LinkStatus st = link_->send(encode_command(params_.map, c));
  switch (st) {
    case LinkStatus::ok:
      cmd_counter_ = c.counter;
      zero_sent_ = !c.amplifiers_enabled && c.voltage == 0.0;
      busy_run_ = 0;
      awaiting_answer_ = params_.timing == CanTiming::lockstep;
      stats_.add(&CanBackendStats::commands);
      break;
    case LinkStatus::busy:
      stats_.add(&CanBackendStats::tx_busy);
      // Lockstep cannot skip a command (the plant would stop advancing); realtime rides out a short
      // queue-full.
      if (params_.timing == CanTiming::lockstep ||
          ++busy_run_ >= static_cast<std::uint32_t>(params_.lost_plant_ticks)) {
        (void)lost(FaultCode::device_lost, "transmit queue full: no node acknowledges the command frames");
        return IoStatus::fault;
      }
      break;
    case LinkStatus::closed:
      (void)lost(FaultCode::device_lost, "the plant closed the link");
      return IoStatus::fault;
    default: {
      const int err = link_->last_error();
      fault_.set(FaultCode::device_error, "can: send on %s failed: %s%s", link_->describe(), errno_text(err),
                 err == ENETDOWN ? " (the interface went down)" : "");
      return trip(FaultCode::device_error);
    }
  }
  if (last_now_s_ >= next_hb_s_) {
    send_heartbeat(enabled_ ? NodeState::operational : NodeState::pre_operational);
    next_hb_s_ = last_now_s_ + params_.heartbeat_period_s;
  }
  return IoStatus::ok;
}

void CanBackend::deactivate() noexcept {
  if (!link_ || !configured_) return;
  if (!zero_sent_) {
    // 0 V with the amplifier-enable bit clear (once: in lockstep every command advances the plant), then
    // tell the plant we are no longer driving.
    if (link_->send(encode_command(params_.map,
                                   CommandFrame{0.0, false, static_cast<std::uint8_t>(cmd_counter_ + 1)})) ==
        LinkStatus::ok) {
      ++cmd_counter_;
      awaiting_answer_ = params_.timing == CanTiming::lockstep && !latched_;
      zero_sent_ = true;
    }
  }
  if (enabled_) send_heartbeat(NodeState::pre_operational);
  enabled_ = false;
}

void CanBackend::cleanup() noexcept {
  deactivate();
  if (link_ && configured_) {
    // Read what the plant still sends (in lockstep: the answer to deactivate()'s 0 V) before closing: a
    // seqpacket socket closed with unread records makes the peer's next read fail with ECONNRESET before it
    // has seen our last command. Bounded; cleanup() is not on the RT path.
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(200);
    ReceivedFrame rf;
    bool answered = !awaiting_answer_;
    while (std::chrono::steady_clock::now() < end) {
      LinkStatus st = LinkStatus::ok;
      while ((st = link_->receive(rf)) == LinkStatus::ok) {
        MeasurementFrame m;
        if (decode_measurement(params_.map, rf.frame, m) && m.command_echo == cmd_counter_) answered = true;
      }
      if (answered || st != LinkStatus::empty) break;
      const LinkStatus ws = link_->wait_readable(20);
      if (ws == LinkStatus::closed || ws == LinkStatus::error) break;
    }
    send_heartbeat(NodeState::stopped);
    while (link_->receive(rf) == LinkStatus::ok) {
    }
  }
  link_.reset();
  injected_link_ = false;
  configured_ = false;
  awaiting_answer_ = false;
}

CanBackendStats CanBackend::stats() const noexcept {
  return stats_.snapshot();
}

}  // namespace aero2::hal
