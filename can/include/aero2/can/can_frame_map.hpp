// The CAN frame map shared by the controller side (hal's CanBackend) and the plant side (sim_backend's
// CanPlantNode), and the codec between the frames and engineering units. docs/can.md is the reference.
//
// Four classic CAN frames, all with DLC 8:
//
//   command     controller → plant   int16 voltage, flags (bit 0: amplifiers on), rolling counter
//   measurement plant → controller   int32 pitch counts, int16 pitch rate (or "none"), echo of the last
//                                    command counter applied, rolling counter
//   heartbeat   both ways            node state (CANopen NMT values), rolling counter
//
// Part of the aero2_can library: it depends on nothing but the C++ standard library and the Linux headers so
// that both the HAL and the standalone plant node can link it. Every function here is real-time safe (plain
// arithmetic on fixed-size data).
#pragma once

#include <linux/can.h>

#include <cstdint>
#include <optional>
#include <string>

namespace aero2::hal {

enum class ByteOrder : std::uint8_t { little, big };

// CANopen NMT states, carried in byte 0 of a heartbeat.
enum class NodeState : std::uint8_t {
  boot_up = 0x00,          // sent once when a node starts: asks the peer to (re)synchronise
  stopped = 0x04,          // the node is shutting down or has faulted: the peer must go to its safe state
  operational = 0x05,      // running
  pre_operational = 0x7F,  // configured, not driving (controller side: amplifiers off)
};

const char* to_string(NodeState s) noexcept;

// Raw identifier values; with extended_ids the 29-bit format is used (CAN_EFF_FLAG set on the wire).
struct CanIds {
  std::uint32_t command = 0x202;               // RPDO1 of the plant node (node 2)
  std::uint32_t measurement = 0x182;           // TPDO1 of the plant node
  std::uint32_t controller_heartbeat = 0x701;  // heartbeat of node 1 (the controller)
  std::uint32_t plant_heartbeat = 0x702;       // heartbeat of node 2 (the plant)
};

struct CanFrameMap {
  CanIds ids;
  bool extended_ids = false;
  ByteOrder byte_order = ByteOrder::little;
  double voltage_v_per_bit = 0.001;   // int16: ±32.767 V at the default scale
  double rate_rad_s_per_bit = 0.001;  // int16: ±32.767 rad/s at the default scale
  int pitch_counts_per_rev = 2048;    // scaling of the int32 pitch counts
};

// The int16 rate value that means "no rate channel".
inline constexpr std::int16_t kRateNotAvailable = INT16_MIN;

struct CommandFrame {
  double voltage = 0.0;
  bool amplifiers_enabled = false;
  std::uint8_t counter = 0;
};

struct MeasurementFrame {
  std::int32_t pitch_counts = 0;
  std::optional<double> pitch_rate_rad_s;  // absent when the plant sends no rate
  std::uint8_t command_echo = 0;           // counter of the last command the plant applied
  std::uint8_t counter = 0;
};

struct HeartbeatFrame {
  NodeState state = NodeState::boot_up;
  std::uint8_t counter = 0;
};

// What a received frame is, by its identifier.
enum class FrameKind : std::uint8_t { command, measurement, controller_heartbeat, plant_heartbeat, other };

// The identifier as it appears in can_frame::can_id (CAN_EFF_FLAG added for extended ids).
canid_t wire_id(const CanFrameMap& map, std::uint32_t id) noexcept;
FrameKind classify(const CanFrameMap& map, const can_frame& frame) noexcept;

// Encoders saturate to the field's range (a command beyond ±32767 bits is sent as the extreme value; the
// configuration checks that the voltage limit fits).
can_frame encode_command(const CanFrameMap& map, const CommandFrame& c) noexcept;
can_frame encode_measurement(const CanFrameMap& map, const MeasurementFrame& m) noexcept;
can_frame encode_heartbeat(const CanFrameMap& map, bool from_plant, const HeartbeatFrame& h) noexcept;

// Decoders return false for a frame that is not of that kind or whose DLC is not 8 (a frame map mismatch).
bool decode_command(const CanFrameMap& map, const can_frame& f, CommandFrame& out) noexcept;
bool decode_measurement(const CanFrameMap& map, const can_frame& f, MeasurementFrame& out) noexcept;
bool decode_heartbeat(const CanFrameMap& map, const can_frame& f, HeartbeatFrame& out) noexcept;

// Counts → radians with the map's counts per revolution.
double counts_to_rad(const CanFrameMap& map, std::int32_t counts) noexcept;

// Checks the map for mistakes a configuration can make (duplicate ids, ids beyond 11/29 bits, a scale that
// cannot carry the voltage limit). Returns an empty string when fine, else what is wrong. Not real-time safe.
std::string check_frame_map(const CanFrameMap& map, double voltage_limit);

}  // namespace aero2::hal
