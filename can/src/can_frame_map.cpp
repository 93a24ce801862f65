#include "aero2/can/can_frame_map.hpp"

#include <cmath>
#include <cstring>
#include <numbers>
#include <set>

namespace aero2::hal {

namespace {

constexpr std::uint8_t kDlc = 8;

void put_u16(ByteOrder order, std::uint8_t* p, std::uint16_t v) noexcept {
  if (order == ByteOrder::little) {
    p[0] = static_cast<std::uint8_t>(v);
    p[1] = static_cast<std::uint8_t>(v >> 8);
  } else {
    p[0] = static_cast<std::uint8_t>(v >> 8);
    p[1] = static_cast<std::uint8_t>(v);
  }
}

void put_u32(ByteOrder order, std::uint8_t* p, std::uint32_t v) noexcept {
  if (order == ByteOrder::little) {
    for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
  } else {
    for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * (3 - i)));
  }
}

std::uint16_t get_u16(ByteOrder order, const std::uint8_t* p) noexcept {
  if (order == ByteOrder::little) return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
  return static_cast<std::uint16_t>((p[0] << 8) | p[1]);
}

std::uint32_t get_u32(ByteOrder order, const std::uint8_t* p) noexcept {
  std::uint32_t v = 0;
  if (order == ByteOrder::little) {
    for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  } else {
    for (int i = 0; i < 4; ++i) v = (v << 8) | p[i];
  }
  return v;
}

// Round to the nearest bit and saturate to the int16 range, keeping INT16_MIN free as the "none" value.
std::int16_t to_int16(double value, double per_bit) noexcept {
  const double bits = std::round(value / per_bit);
  if (!(bits > -32767.0)) return -32767;  // also catches NaN: the codec never emits a non-value
  if (bits > 32767.0) return 32767;
  return static_cast<std::int16_t>(bits);
}

can_frame blank(canid_t id) noexcept {
  can_frame f;
  std::memset(&f, 0, sizeof f);
  f.can_id = id;
  f.len = kDlc;
  return f;
}

bool is_data_frame_of(const CanFrameMap& map, const can_frame& f, std::uint32_t id) noexcept {
  return (f.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG | CAN_EFF_MASK)) == wire_id(map, id) &&
         f.len == kDlc;
}

}  // namespace

const char* to_string(NodeState s) noexcept {
  switch (s) {
    case NodeState::boot_up:
      return "boot-up";
    case NodeState::stopped:
      return "stopped";
    case NodeState::operational:
      return "operational";
    case NodeState::pre_operational:
      return "pre-operational";
  }
  return "unknown";
}

canid_t wire_id(const CanFrameMap& map, std::uint32_t id) noexcept {
  return map.extended_ids ? ((id & CAN_EFF_MASK) | CAN_EFF_FLAG) : (id & CAN_SFF_MASK);
}

FrameKind classify(const CanFrameMap& map, const can_frame& frame) noexcept {
  if ((frame.can_id & (CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0) return FrameKind::other;
  const canid_t id = frame.can_id & (CAN_EFF_FLAG | CAN_EFF_MASK);
  if (id == wire_id(map, map.ids.command)) return FrameKind::command;
  if (id == wire_id(map, map.ids.measurement)) return FrameKind::measurement;
  if (id == wire_id(map, map.ids.controller_heartbeat)) return FrameKind::controller_heartbeat;
  if (id == wire_id(map, map.ids.plant_heartbeat)) return FrameKind::plant_heartbeat;
  return FrameKind::other;
}

can_frame encode_command(const CanFrameMap& map, const CommandFrame& c) noexcept {
  can_frame f = blank(wire_id(map, map.ids.command));
  put_u16(map.byte_order, &f.data[0], static_cast<std::uint16_t>(to_int16(c.voltage, map.voltage_v_per_bit)));
  f.data[2] = c.amplifiers_enabled ? 0x01 : 0x00;
  f.data[3] = c.counter;
  return f;
}

can_frame encode_measurement(const CanFrameMap& map, const MeasurementFrame& m) noexcept {
  can_frame f = blank(wire_id(map, map.ids.measurement));
  put_u32(map.byte_order, &f.data[0], static_cast<std::uint32_t>(m.pitch_counts));
  const std::int16_t rate =
      m.pitch_rate_rad_s ? to_int16(*m.pitch_rate_rad_s, map.rate_rad_s_per_bit) : kRateNotAvailable;
  put_u16(map.byte_order, &f.data[4], static_cast<std::uint16_t>(rate));
  f.data[6] = m.command_echo;
  f.data[7] = m.counter;
  return f;
}

can_frame encode_heartbeat(const CanFrameMap& map, bool from_plant, const HeartbeatFrame& h) noexcept {
  can_frame f = blank(wire_id(map, from_plant ? map.ids.plant_heartbeat : map.ids.controller_heartbeat));
  f.data[0] = static_cast<std::uint8_t>(h.state);
  f.data[1] = h.counter;
  return f;
}

bool decode_command(const CanFrameMap& map, const can_frame& f, CommandFrame& out) noexcept {
  if (!is_data_frame_of(map, f, map.ids.command)) return false;
  const auto bits = static_cast<std::int16_t>(get_u16(map.byte_order, &f.data[0]));
  out.voltage = static_cast<double>(bits) * map.voltage_v_per_bit;
  out.amplifiers_enabled = (f.data[2] & 0x01) != 0;
  out.counter = f.data[3];
  return true;
}

bool decode_measurement(const CanFrameMap& map, const can_frame& f, MeasurementFrame& out) noexcept {
  if (!is_data_frame_of(map, f, map.ids.measurement)) return false;
  out.pitch_counts = static_cast<std::int32_t>(get_u32(map.byte_order, &f.data[0]));
  const auto rate = static_cast<std::int16_t>(get_u16(map.byte_order, &f.data[4]));
  if (rate == kRateNotAvailable) {
    out.pitch_rate_rad_s.reset();
  } else {
    out.pitch_rate_rad_s = static_cast<double>(rate) * map.rate_rad_s_per_bit;
  }
  out.command_echo = f.data[6];
  out.counter = f.data[7];
  return true;
}

bool decode_heartbeat(const CanFrameMap& map, const can_frame& f, HeartbeatFrame& out) noexcept {
  const bool ok = is_data_frame_of(map, f, map.ids.plant_heartbeat) ||
                  is_data_frame_of(map, f, map.ids.controller_heartbeat);
  if (!ok) return false;
  out.state = static_cast<NodeState>(f.data[0]);
  out.counter = f.data[1];
  return true;
}

double counts_to_rad(const CanFrameMap& map, std::int32_t counts) noexcept {
  return 2.0 * std::numbers::pi * static_cast<double>(counts) / static_cast<double>(map.pitch_counts_per_rev);
}

std::string check_frame_map(const CanFrameMap& map, double voltage_limit) {
  const std::uint32_t max_id = map.extended_ids ? CAN_EFF_MASK : CAN_SFF_MASK;
  const std::pair<const char*, std::uint32_t> ids[] = {{"command", map.ids.command},
                                                       {"measurement", map.ids.measurement},
                                                       {"controller_heartbeat", map.ids.controller_heartbeat},
                                                       {"plant_heartbeat", map.ids.plant_heartbeat}};
  std::set<std::uint32_t> seen;
  for (const auto& [name, id] : ids) {
    if (id > max_id) {
      return std::string("ids.") + name + " does not fit in " + (map.extended_ids ? "29" : "11") +
             " bits (set extended_ids: true for 29-bit identifiers)";
    }
    if (!seen.insert(id).second)
      return std::string("ids.") + name + " is used twice: every frame needs its own id";
  }
  if (!(voltage_limit / map.voltage_v_per_bit <= 32767.0)) {
    return "scaling.voltage_v_per_bit is too fine to carry the voltage limit in an int16 (need >= " +
           std::to_string(voltage_limit / 32767.0) + ")";
  }
  if (!(map.pitch_counts_per_rev > 0)) return "scaling.pitch_counts_per_rev must be > 0";
  return {};
}

}  // namespace aero2::hal
