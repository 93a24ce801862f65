// The frame map codec (docs/can.md): byte layout, byte order, scaling, saturation, and the config section.
#include <catch2/catch.hpp>
#include <fstream>
#include <sstream>

#include "aero2/can/can_frame_map.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;
using namespace aero2::hal;

TEST_CASE("CAN command frame layout, little and big endian", "[can][codec]") {
  CanFrameMap map;
  const can_frame f = encode_command(map, CommandFrame{12.345, true, 7});
  CHECK(f.can_id == 0x202U);
  CHECK(f.len == 8);
  CHECK(f.data[0] == 0x39);  // 12345 mV = 0x3039, little endian
  CHECK(f.data[1] == 0x30);
  CHECK(f.data[2] == 0x01);
  CHECK(f.data[3] == 7);
  for (int i = 4; i < 8; ++i) CHECK(f.data[i] == 0);
  CommandFrame back;
  REQUIRE(decode_command(map, f, back));
  CHECK(back.voltage == Approx(12.345).margin(0.0005));
  CHECK(back.amplifiers_enabled);
  CHECK(back.counter == 7);

  map.byte_order = ByteOrder::big;
  const can_frame b = encode_command(map, CommandFrame{-1.0, false, 255});
  CHECK(b.data[0] == 0xFC);  // -1000 = 0xFC18
  CHECK(b.data[1] == 0x18);
  CHECK(b.data[2] == 0x00);
  REQUIRE(decode_command(map, b, back));
  CHECK(back.voltage == Approx(-1.0));
  CHECK_FALSE(back.amplifiers_enabled);
}

TEST_CASE("CAN command voltages saturate at the int16 range and round to the bit", "[can][codec]") {
  CanFrameMap map;
  CommandFrame back;
  REQUIRE(decode_command(map, encode_command(map, CommandFrame{40.0, true, 0}), back));
  CHECK(back.voltage == Approx(32.767));
  REQUIRE(decode_command(map, encode_command(map, CommandFrame{-40.0, true, 0}), back));
  CHECK(back.voltage == Approx(-32.767));
  REQUIRE(decode_command(map, encode_command(map, CommandFrame{0.0014, true, 0}), back));
  CHECK(back.voltage == Approx(0.001));
  map.voltage_v_per_bit = 0.01;
  REQUIRE(decode_command(map, encode_command(map, CommandFrame{23.996, true, 0}), back));
  CHECK(back.voltage == Approx(24.0));
}

TEST_CASE("CAN measurement frame: counts, optional rate, echo and counter", "[can][codec]") {
  CanFrameMap map;
  MeasurementFrame m;
  m.pitch_counts = -123456;
  m.command_echo = 42;
  m.counter = 200;
  can_frame f = encode_measurement(map, m);
  CHECK(f.can_id == 0x182U);
  // -123456 = 0xFFFE1DC0 little endian; no rate = 0x8000
  CHECK(f.data[0] == 0xC0);
  CHECK(f.data[1] == 0x1D);
  CHECK(f.data[2] == 0xFE);
  CHECK(f.data[3] == 0xFF);
  CHECK(f.data[4] == 0x00);
  CHECK(f.data[5] == 0x80);
  CHECK(f.data[6] == 42);
  CHECK(f.data[7] == 200);
  MeasurementFrame back;
  back.pitch_rate_rad_s = 1.0;
  REQUIRE(decode_measurement(map, f, back));
  CHECK(back.pitch_counts == -123456);
  CHECK_FALSE(back.pitch_rate_rad_s.has_value());
  CHECK(back.command_echo == 42);
  CHECK(back.counter == 200);
  CHECK(counts_to_rad(map, 512) == Approx(3.14159265358979 / 2.0));

  m.pitch_rate_rad_s = -1.5;
  map.byte_order = ByteOrder::big;
  f = encode_measurement(map, m);
  CHECK(f.data[0] == 0xFF);  // big endian puts the high byte first
  CHECK(f.data[3] == 0xC0);
  REQUIRE(decode_measurement(map, f, back));
  CHECK(back.pitch_counts == -123456);
  REQUIRE(back.pitch_rate_rad_s.has_value());
  CHECK(*back.pitch_rate_rad_s == Approx(-1.5));
}

TEST_CASE("CAN heartbeats, extended ids, and frames that are not ours", "[can][codec]") {
  CanFrameMap map;
  const can_frame hb = encode_heartbeat(map, true, HeartbeatFrame{NodeState::operational, 9});
  CHECK(hb.can_id == 0x702U);
  CHECK(hb.data[0] == 0x05);
  CHECK(hb.data[1] == 9);
  CHECK(classify(map, hb) == FrameKind::plant_heartbeat);
  CHECK(classify(map, encode_heartbeat(map, false, {})) == FrameKind::controller_heartbeat);

  // A remote request or a short frame on our id is not a measurement.
  can_frame f = encode_measurement(map, {});
  MeasurementFrame m;
  f.len = 6;
  CHECK_FALSE(decode_measurement(map, f, m));
  f.len = 8;
  f.can_id |= CAN_RTR_FLAG;
  CHECK(classify(map, f) == FrameKind::other);
  CHECK_FALSE(decode_measurement(map, f, m));

  CanFrameMap ext;
  ext.extended_ids = true;
  ext.ids.measurement = 0x18FF0182;
  const can_frame e = encode_measurement(ext, {});
  CHECK(e.can_id == (0x18FF0182U | CAN_EFF_FLAG));
  CHECK(classify(ext, e) == FrameKind::measurement);
  can_frame standard = e;
  standard.can_id = 0x182;  // same low bits in the 11-bit format: a different frame
  CHECK(classify(ext, standard) == FrameKind::other);
}

TEST_CASE("CAN frame map checks catch duplicate ids, oversize ids and a too-fine voltage scale",
          "[can][codec]") {
  CanFrameMap map;
  CHECK(check_frame_map(map, 24.0).empty());
  map.ids.plant_heartbeat = map.ids.command;
  CHECK_THAT(check_frame_map(map, 24.0), Catch::Contains("used twice"));
  map = {};
  map.ids.command = 0x800;
  CHECK_THAT(check_frame_map(map, 24.0), Catch::Contains("11 bits"));
  map.extended_ids = true;
  CHECK(check_frame_map(map, 24.0).empty());
  map = {};
  map.voltage_v_per_bit = 0.0005;  // ±16.4 V cannot carry 24 V
  CHECK_THAT(check_frame_map(map, 24.0), Catch::Contains("voltage_v_per_bit"));
}

namespace {

// In configs/ so that the file paths sim.yaml names (relative to its folder) resolve.
const char* const kPretend = AERO2_SOURCE_DIR "/configs/test.yaml";

std::string sim_yaml() {
  std::ifstream in(AERO2_SOURCE_DIR "/configs/sim.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string config_error(const std::string& can_section) {
  try {
    (void)config::load_system_config_string(sim_yaml() + can_section, kPretend);
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("The can: section: defaults, hex ids, and file:line errors", "[can][config]") {
  const auto defaults = config::load_system_config_string(sim_yaml(), kPretend);
  CHECK(defaults.can.link.kind == CanLinkKind::socketcan);
  CHECK(defaults.can.link.interface == "vcan0");
  CHECK(defaults.can.timing == CanTiming::realtime);
  CHECK(defaults.can.map.pitch_counts_per_rev == defaults.sim.plant.encoder_counts_per_rev);
  CHECK(defaults.can.plant.period_s == Approx(defaults.loop.base_period_s));

  const auto c = config::load_system_config_string(sim_yaml() + R"(
can:
  link: seqpacket
  seqpacket_path: /tmp/aero2-plant.sock
  timing: lockstep
  byte_order: big
  lost_plant_ticks: 7
  ids: {command: 0x123, measurement: 0x124, controller_heartbeat: 1793, plant_heartbeat: 0x70A}
  scaling: {voltage_v_per_bit: 0.002, pitch_counts_per_rev: 2880}
  plant: {send_rate: true}
)",
                                                   kPretend);
  CHECK(c.can.link.kind == CanLinkKind::seqpacket);
  CHECK(c.can.link.seqpacket_path == "/tmp/aero2-plant.sock");
  CHECK(c.can.timing == CanTiming::lockstep);
  CHECK(c.can.map.byte_order == ByteOrder::big);
  CHECK(c.can.lost_plant_ticks == 7);
  CHECK(c.can.map.ids.command == 0x123U);
  CHECK(c.can.map.ids.controller_heartbeat == 1793U);
  CHECK(c.can.map.ids.plant_heartbeat == 0x70AU);
  CHECK(c.can.map.voltage_v_per_bit == Approx(0.002));
  CHECK(c.can.map.pitch_counts_per_rev == 2880);
  CHECK(c.can.plant.send_rate);

  CHECK_THAT(config_error("can:\n  link: seqpacket\n"),
             Catch::Contains("test.yaml:") && Catch::Contains("seqpacket_path and seqpacket_fd"));
  CHECK_THAT(config_error("can:\n  ids: {command: 0702}\n"),
             Catch::Contains("can.ids.command") && Catch::Contains("octal"));
  CHECK_THAT(config_error("can:\n  ids: {command: 0x182}\n"), Catch::Contains("used twice"));
  CHECK_THAT(config_error("can:\n  timing: lockstep\n  plant: {period_ms: 1}\n"),
             Catch::Contains("can.plant.period_ms") && Catch::Contains("loop.base_period_ms"));
  CHECK_THAT(config_error("can:\n  interfce: vcan0\n"), Catch::Contains("can.interfce"));
  CHECK_THAT(config_error("can:\n  heartbeat_period_ms: 100\n  heartbeat_timeout_ms: 50\n"),
             Catch::Contains("heartbeat_timeout_ms"));
}

TEST_CASE("configs/can.yaml loads and selects the can backend", "[can][config]") {
  const auto c = config::load_system_config(AERO2_SOURCE_DIR "/configs/can.yaml");
  CHECK(c.backend == "can");
  CHECK(check_frame_map(c.can.map, c.loop.voltage_limit).empty());
}
