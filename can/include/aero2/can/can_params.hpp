// The `can:` section of a configuration file as plain data, shared by the CAN backend (controller side) and
// the aero2-plant node (plant side) so that both read the same frame map and timing from one file.
// Parsed by hal/can_config.hpp; docs/can.md lists every key. Part of aero2_can (no dependencies).
#pragma once

#include <string>

#include "aero2/can/can_frame_map.hpp"

namespace aero2::hal {

enum class CanLinkKind : std::uint8_t { socketcan, seqpacket };

// How the two sides share time.
enum class CanTiming : std::uint8_t {
  // The plant advances exactly one base period per command frame and answers each with a measurement; the
  // backend waits (bounded) for that answer in read(). Deterministic: used with the virtual clock.
  lockstep,
  // The plant runs on its own clock (clock_nanosleep), sends a measurement every period and applies the
  // newest command; the backend drains the queue without waiting. How a bench behaves.
  realtime,
};

struct CanLinkParams {
  CanLinkKind kind = CanLinkKind::socketcan;
  std::string interface = "vcan0";  // socketcan
  std::string seqpacket_path;       // seqpacket: the plant listens here, the backend connects
  int seqpacket_fd = -1;            // seqpacket: an inherited socketpair end instead of a path (tests)
  int connect_timeout_ms = 2000;    // how long configure() waits for the plant to appear and answer
};

// The plant node's own behaviour (aero2-plant).
struct CanPlantNodeOptions {
  double period_s = 0.002;          // plant step; in lockstep it must equal the loop's base period
  double command_timeout_s = 0.05;  // realtime: no command for this long → 0 V, amplifiers off
  bool send_rate = false;           // put the model's pitch rate in the measurement (a rate sensor)
};

struct CanParams {
  CanFrameMap map;
  CanLinkParams link;
  CanTiming timing = CanTiming::realtime;
  int lost_plant_ticks = 5;           // realtime: no new measurement for this many base ticks → safe state
  double heartbeat_period_s = 0.1;    // both nodes send a heartbeat this often
  double heartbeat_timeout_s = 0.35;  // no heartbeat from the peer for this long → safe state
  int lockstep_timeout_ms = 1000;     // lockstep: longest wait for the answer to one command
  CanPlantNodeOptions plant;
};

inline const char* to_string(CanTiming t) noexcept {
  return t == CanTiming::lockstep ? "lockstep" : "realtime";
}

}  // namespace aero2::hal
