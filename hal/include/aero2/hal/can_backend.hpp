// The CAN backend: the plant (or a CAN I/O node: encoder + drive) on a CAN bus, as docs/can.md's frame map
// says. write() sends the voltage command; read() takes the newest measurement; both nodes send heartbeats.
//
// Timing (CanParams::timing):
//   realtime  read() drains the receive queue without blocking and uses the newest measurement; no new one
//   for
//             lost_plant_ticks base ticks trips to the safe state.
//   lockstep  each command makes the plant advance one base period and answer; read() waits (poll(), bounded
//             by lockstep_timeout_ms) for the measurement answering the last command. With the virtual clock
//             this reproduces the in-process sim backend tick for tick.
//
// A lost plant — the link closed, no measurement for lost_plant_ticks ticks, a jump in the measurement's
// rolling counter, no plant heartbeat for heartbeat_timeout, a plant heartbeat saying stopped or boot-up,
// bus-off — makes read() return IoStatus::fault with FaultCode::device_lost (device_error for bus and
// protocol errors) and a text starting "can: lost plant" that says how many ticks passed since the last
// measurement. The fault latches until the next configure().
//
// configure()/activate() are not real-time safe (they open the link and wait for the plant; they throw
// hal::Error with a one-line cause and fix). read()/write()/deactivate() are real-time safe: non-blocking
// send/recvmsg, poll() in lockstep, clock reads through the vDSO, no allocation or locking.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>

#include "aero2/base/atomic_counters.hpp"
#include "aero2/can/can_link.hpp"
#include "aero2/can/can_params.hpp"
#include "aero2/hal/backend.hpp"

namespace aero2::hal {

// Counters for telemetry and tests, readable from any thread while the loop runs.
struct CanBackendStats {
  std::uint64_t measurements = 0;  // measurement frames received
  std::uint64_t commands = 0;      // command frames sent
  std::uint64_t tx_busy = 0;       // sends refused because the transmit queue was full
  std::uint64_t plant_heartbeats = 0;
  std::uint64_t error_frames = 0;  // SocketCAN error frames (controller warnings, bus-off)
  std::int64_t last_age_ns = 0;    // age of the measurement used at the last read (socket timestamp → read)
  std::int64_t max_age_ns = 0;     // largest such age since activate()
  std::int64_t max_wait_ns = 0;    // lockstep: longest wait in read() for an answer
  std::uint32_t ticks_since_measurement = 0;
};

class CanBackend final : public Backend {
 public:
  // base_period_s: the loop's base period (heartbeats and lost-plant ticks are counted in it).
  CanBackend(const CanParams& params, double base_period_s);
  // With a link made by the caller (a socketpair end in tests); later configure() calls after cleanup() open
  // params.link as usual.
  CanBackend(const CanParams& params, double base_period_s, std::unique_ptr<CanLink> link);
  ~CanBackend() override;

  std::string_view name() const noexcept override { return "can"; }
  void configure() override;
  void activate() override;
  IoStatus read(double now_s, Measurement& out) noexcept override;
  IoStatus write(const Command& command) noexcept override;
  void deactivate() noexcept override;
  void cleanup() noexcept override;
  const Fault& fault() const noexcept override { return fault_; }
  int pitch_counts_per_rev() const noexcept override { return params_.map.pitch_counts_per_rev; }

  // Thread-safe snapshot of the counters (relaxed atomics).
  CanBackendStats stats() const noexcept;
  // The link in use ("vcan0", "seqpacket:/path"), or "" before configure(). Not real-time safe.
  std::string link_description() const;

 private:
  enum class DrainResult : std::uint8_t { ok, fault };
  DrainResult drain(double now_s, bool& answered) noexcept;
  IoStatus lost(FaultCode code, const char* what) noexcept;  // latches the fault with the tick count
  IoStatus trip(FaultCode code) noexcept;                    // latches fault_ as already set
  void send_heartbeat(NodeState state) noexcept;
  void fill(double now_s, Measurement& out) const noexcept;
  std::unique_ptr<CanLink> open_link() const;

  CanParams params_;
  double base_period_s_;
  std::unique_ptr<CanLink> link_;
  Fault fault_;
  bool configured_ = false;
  bool enabled_ = false;
  bool latched_ = false;  // a fault was reported: read/write return fault until configure()
  bool resync_ = false;   // first read after activate(): accept any counter (frames may have queued up)
  bool awaiting_answer_ = false;
  bool injected_link_ = false;  // the link came from the constructor: configure() does not replace it
  bool zero_sent_ = false;  // the last command sent was 0 V, amplifiers off: deactivate() need not repeat it
  bool have_counter_ = false;
  std::uint8_t meas_counter_ = 0;
  std::uint8_t cmd_counter_ = 0xFF;  // the first command carries counter 0
  std::uint8_t hb_counter_ = 0;
  std::uint32_t busy_run_ = 0;  // consecutive ticks whose command could not be sent
  std::uint32_t ticks_since_meas_ = 0;
  MeasurementFrame newest_{};
  std::int64_t newest_rx_ns_ = 0;
  double last_now_s_ = 0.0;
  double last_plant_hb_s_ = 0.0;
  double next_hb_s_ = 0.0;

  // Written on the loop thread (relaxed atomics), read by stats() from any thread.
  using S = CanBackendStats;
  base::AtomicCounters<S, &S::measurements, &S::commands, &S::tx_busy, &S::plant_heartbeats, &S::error_frames,
                       &S::last_age_ns, &S::max_age_ns, &S::max_wait_ns, &S::ticks_since_measurement>
      stats_;
};

}  // namespace aero2::hal
