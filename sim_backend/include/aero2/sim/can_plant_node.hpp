// The simulated plant as a CAN node: SimPlant behind docs/can.md's frame map, so a controller on the other
// end of the bus (aero2d with backend: can, or any CAN controller) cannot tell it from the bench's I/O node.
//
//   lockstep  every command frame advances the plant exactly one period with that command and is answered by
//             one measurement (echoing the command's counter). A controller boot-up heartbeat resets the
//             plant to its initial state at time 0 and is answered by a heartbeat and a measurement.
//   realtime  the node runs on its own clock (clock_nanosleep, absolute deadlines): each period it applies
//   the
//             newest command, advances, and sends a measurement; no command for command_timeout (or a
//             controller heartbeat other than operational) → 0 V. A boot-up heartbeat is answered at once
//             (without reset: a bench does not reset when a controller connects).
//
// Both send a heartbeat every heartbeat period (plant time) and "stopped" when they end. serve() blocks and
// is meant for its own thread or process; it is not real-time safe itself (it may accept connections), but
// the per-frame work is plain arithmetic. Depends on aero2_can (frame map and links), not on the HAL.
#pragma once

#include <atomic>
#include <cstdint>
#include <vector>

#include "aero2/base/atomic_counters.hpp"
#include "aero2/can/can_link.hpp"
#include "aero2/can/can_params.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::sim {

struct CanPlantNodeStats {
  std::uint64_t commands = 0;          // command frames applied
  std::uint64_t measurements = 0;      // measurement frames sent
  std::uint64_t resets = 0;            // lockstep resets on a controller boot-up
  std::uint64_t command_timeouts = 0;  // realtime: times the command timed out and the node went to 0 V
  std::uint64_t overruns = 0;          // realtime: periods skipped because the node woke up late
  std::uint64_t sessions = 0;          // links served (connections accepted)
  std::uint64_t bad_frames = 0;        // frames on our ids with the wrong DLC (ignored)
  std::uint64_t tx_refused = 0;        // measurements the link refused (queue full): not sent, not counted
};

class CanPlantNode {
 public:
  CanPlantNode(const hal::CanParams& can, const PlantParams& plant, const PlantState& initial = {});

  enum class End : std::uint8_t { stopped, link_closed, link_error };

  // Serves one link until stop becomes true (sends the stopped heartbeat, returns stopped) or the link ends.
  End serve(hal::CanLink& link, const std::atomic<bool>& stop);
  // Serves controllers connecting at the listener, one after another, until stop. In realtime the plant
  // keeps running at 0 V between connections.
  void serve(hal::SeqpacketListener& listener, const std::atomic<bool>& stop);

  // Test hook: while muted the node keeps simulating and reading but sends nothing, as a node that hangs
  // without closing its socket (the backend must notice from the missing measurements). Any thread.
  void set_mute(bool mute) noexcept { mute_.store(mute, std::memory_order_relaxed); }

  // The ids the plant side receives (command, controller heartbeat) as wire ids, for opening its link.
  static std::vector<canid_t> accepted_ids(const hal::CanFrameMap& map);

  CanPlantNodeStats stats() const noexcept;  // any thread
  // The plant; read it only when serve() is not running.
  const SimPlant& plant() const { return plant_; }

 private:
  End run(hal::CanLink* fixed, hal::SeqpacketListener* listener, const std::atomic<bool>& stop);
  // Handles every frame waiting on the link; false when the link closed or failed (end set).
  bool handle_frames(hal::CanLink& link, End& end);
  void on_command(hal::CanLink& link, const hal::CommandFrame& c);
  void on_controller_heartbeat(hal::CanLink& link, const hal::HeartbeatFrame& h);
  void send_measurement(hal::CanLink& link);
  void send_heartbeat(hal::CanLink& link, hal::NodeState state);
  void maybe_heartbeat(hal::CanLink& link);
  void reset_plant();

  hal::CanParams can_;
  PlantState initial_;
  SimPlant plant_;
  std::vector<canid_t> accept_;
  double time_s_ = 0.0;  // plant time since the last reset
  double next_hb_s_ = 0.0;
  double last_command_s_ = -1.0;  // realtime: plant time of the last command, < 0 before the first
  double voltage_ = 0.0;          // realtime: the command being applied
  bool enabled_ = false;
  bool timed_out_ = true;
  hal::NodeState controller_state_ = hal::NodeState::pre_operational;
  std::uint8_t echo_ = 0xFF;  // counter of the last command applied; 0xFF after a reset (none yet)
  std::uint8_t meas_counter_ = 0;
  std::uint8_t hb_counter_ = 0;
  std::atomic<bool> mute_{false};

  // Written by the serving thread (relaxed atomics), read by stats() from any thread.
  using S = CanPlantNodeStats;
  base::AtomicCounters<S, &S::commands, &S::measurements, &S::resets, &S::command_timeouts, &S::overruns,
                       &S::sessions, &S::bad_frames, &S::tx_refused>
      stats_;
};

}  // namespace aero2::sim
