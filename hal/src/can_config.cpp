#include "aero2/hal/can_config.hpp"

#include <cctype>
#include <cmath>

namespace aero2::hal {

namespace {

// CAN ids are written in hex (0x202) or decimal (514). A leading zero without x is refused because YAML would
// read 0702 as octal, which is never what a frame-map author means.
std::uint32_t parse_id(const config::ConfigNode& node, std::string_view key, std::uint32_t fallback) {
  if (!node.has(key)) {
    (void)node.string(key, "");  // mark as read
    return fallback;
  }
  const std::string text = node.string(key);
  bool hex = text.size() > 2 && text[0] == '0' && (text[1] == 'x' || text[1] == 'X');
  const std::string digits = hex ? text.substr(2) : text;
  if (digits.empty() || digits.size() > 8) node.fail(key, "expected a CAN id like 0x202, got '" + text + "'");
  for (char ch : digits) {
    const bool ok = hex ? std::isxdigit(static_cast<unsigned char>(ch)) != 0
                        : std::isdigit(static_cast<unsigned char>(ch)) != 0;
    if (!ok) node.fail(key, "expected a CAN id like 0x202, got '" + text + "'");
  }
  if (!hex && digits.size() > 1 && digits[0] == '0') {
    node.fail(key, "ambiguous id '" + text + "' (YAML reads it as octal): write hex ids with 0x, e.g. 0x" +
                       digits.substr(1));
  }
  const unsigned long long v = std::stoull(digits, nullptr, hex ? 16 : 10);
  if (v > CAN_EFF_MASK) node.fail(key, "a CAN id has at most 29 bits, got '" + text + "'");
  return static_cast<std::uint32_t>(v);
}

}  // namespace

CanParams parse_can(const config::ConfigNode& node, int plant_counts_per_rev, double base_period_s,
                    double voltage_limit) {
  CanParams p;
  p.link.kind = node.choice("link", "socketcan", {"socketcan", "seqpacket"}) == "seqpacket"
                    ? CanLinkKind::seqpacket
                    : CanLinkKind::socketcan;
  p.link.interface = node.string("interface", p.link.interface);
  if (p.link.interface.empty() || p.link.interface.size() > 15) {
    node.fail("interface", "an interface name has 1..15 characters");
  }
  p.link.seqpacket_path = node.string("seqpacket_path", "");
  p.link.seqpacket_fd = static_cast<int>(node.integer_in("seqpacket_fd", -1, -1, 1 << 20));
  if (p.link.kind == CanLinkKind::seqpacket) {
    const bool has_path = !p.link.seqpacket_path.empty();
    const bool has_fd = p.link.seqpacket_fd >= 0;
    if (has_path == has_fd)
      node.fail("link", "link: seqpacket needs exactly one of seqpacket_path and seqpacket_fd");
    if (p.link.seqpacket_path.size() > 107)
      node.fail("seqpacket_path", "a socket path has at most 107 characters");
  }
  p.link.connect_timeout_ms =
      static_cast<int>(node.integer_in("connect_timeout_ms", p.link.connect_timeout_ms, 10, 600000));

  p.timing = node.choice("timing", "realtime", {"lockstep", "realtime"}) == "lockstep" ? CanTiming::lockstep
                                                                                       : CanTiming::realtime;
  p.lost_plant_ticks = static_cast<int>(node.integer_in("lost_plant_ticks", p.lost_plant_ticks, 1, 1000));
  p.heartbeat_period_s =
      node.number_in("heartbeat_period_ms", p.heartbeat_period_s * 1e3, 1.0, 10000.0) * 1e-3;
  p.heartbeat_timeout_s =
      node.number_in("heartbeat_timeout_ms", 3.5 * p.heartbeat_period_s * 1e3, 1.0, 60000.0) * 1e-3;
  if (!(p.heartbeat_timeout_s > p.heartbeat_period_s)) {
    node.fail("heartbeat_timeout_ms", "must exceed heartbeat_period_ms, or every heartbeat would time out");
  }
  p.lockstep_timeout_ms =
      static_cast<int>(node.integer_in("lockstep_timeout_ms", p.lockstep_timeout_ms, 1, 600000));

  p.map.extended_ids = node.boolean("extended_ids", false);
  p.map.byte_order =
      node.choice("byte_order", "little", {"little", "big"}) == "big" ? ByteOrder::big : ByteOrder::little;
  const config::ConfigNode ids = node.child_or_empty("ids");
  p.map.ids.command = parse_id(ids, "command", p.map.ids.command);
  p.map.ids.measurement = parse_id(ids, "measurement", p.map.ids.measurement);
  p.map.ids.controller_heartbeat = parse_id(ids, "controller_heartbeat", p.map.ids.controller_heartbeat);
  p.map.ids.plant_heartbeat = parse_id(ids, "plant_heartbeat", p.map.ids.plant_heartbeat);
  const config::ConfigNode scaling = node.child_or_empty("scaling");
  p.map.voltage_v_per_bit = scaling.number_in("voltage_v_per_bit", p.map.voltage_v_per_bit, 1e-6, 1.0);
  p.map.rate_rad_s_per_bit = scaling.number_in("rate_rad_s_per_bit", p.map.rate_rad_s_per_bit, 1e-7, 1.0);
  p.map.pitch_counts_per_rev =
      static_cast<int>(scaling.integer_in("pitch_counts_per_rev", plant_counts_per_rev, 16, 1 << 24));
  const std::string problem = check_frame_map(p.map, voltage_limit);
  if (!problem.empty()) {
    if (problem.rfind("ids.", 0) == 0) ids.fail_here(problem.substr(4));
    scaling.fail_here(problem.substr(problem.find('.') + 1));
  }

  const config::ConfigNode plant = node.child_or_empty("plant");
  p.plant.period_s = plant.number_in("period_ms", base_period_s * 1e3, 0.1, 100.0) * 1e-3;
  if (p.timing == CanTiming::lockstep && std::abs(p.plant.period_s - base_period_s) > 1e-9) {
    plant.fail("period_ms",
               "with timing: lockstep the plant advances one base period per command: must equal "
               "loop.base_period_ms");
  }
  p.plant.command_timeout_s =
      plant.number_in("command_timeout_ms", p.plant.command_timeout_s * 1e3, 1.0, 10000.0) * 1e-3;
  if (p.plant.command_timeout_s < p.plant.period_s) {
    plant.fail("command_timeout_ms", "must be at least one plant period");
  }
  p.plant.send_rate = plant.boolean("send_rate", p.plant.send_rate);
  return p;
}

}  // namespace aero2::hal
