#include "fuzz_targets.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "aero2/can/can_frame_map.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/controllers/safetensors.hpp"
#include "aero2/daemon/control_socket_server.hpp"
#include "aero2/daemon/sample_recorder.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::fuzz {

namespace {

// The last-resort path (docs/architecture.md "Logging"): the line right before abort(), in a harness that may
// run without aero2::log::init (libFuzzer's own main), so straight to stderr.
[[noreturn]] void breach(const char* target, const char* what) {
  std::fprintf(stderr, "fuzz %s: contract breach: %s\n", target, what);
  std::fflush(stderr);
  std::abort();
}

}  // namespace

int config_reader(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    // A pretend file in a folder that holds no policy: relative file keys resolve to nothing readable.
    (void)config::load_system_config_string(text, "/nonexistent/fuzz.yaml");
  } catch (const config::ConfigError& e) {
    // The promise: every configuration problem is a ConfigError naming the file (aero2d exits 2 with it).
    if (std::strstr(e.what(), "fuzz.yaml") == nullptr) breach("config", e.what());
  } catch (const std::exception& e) {
    breach("config", e.what());  // would exit 1 without file and key
  }
  return 0;
}

int safetensors(const std::uint8_t* data, std::size_t size) {
  try {
    const auto file = ctl::SafetensorsFile::parse({data, size});
    for (const auto& t : file.tensors()) {
      if (t.dtype == ctl::Dtype::f32 || t.dtype == ctl::Dtype::f64) {
        const auto v = file.values(t);
        if (v.size() != t.elements) breach("safetensors", "values() size differs from the element count");
      }
    }
  } catch (const ctl::SafetensorsError&) {
  } catch (const std::exception& e) {
    breach("safetensors", e.what());
  }
  return 0;
}

int control_request(const std::uint8_t* data, std::size_t size) {
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  nlohmann::json out;
  std::string error;
  try {
    const bool ok = daemon::parse_control_request(line, 64 * 1024, out, error);
    if (ok && !out.is_object()) breach("control_request", "accepted a request that is not an object");
    if (!ok && error.empty()) breach("control_request", "refused without a reason");
    if (ok) (void)daemon::error_reply(out.dump());  // the reply path serialises what was parsed
  } catch (const std::exception& e) {
    breach("control_request", e.what());  // the server thread must never see an exception here
  }
  return 0;
}

int can_frame(const std::uint8_t* data, std::size_t size) {
  // Byte 0 picks the map's options, bytes 1-4 the identifier, byte 5 the DLC, the rest the payload.
  if (size < 6) return 0;
  hal::CanFrameMap map;
  map.extended_ids = (data[0] & 1U) != 0;
  map.byte_order = (data[0] & 2U) != 0 ? hal::ByteOrder::big : hal::ByteOrder::little;
  if ((data[0] & 4U) != 0) map.pitch_counts_per_rev = 1 + data[0];
  ::can_frame f{};
  std::memcpy(&f.can_id, data + 1, 4);
  f.len = data[5];  // any value: a driver bug or a hostile peer
  std::memcpy(f.data, data + 6, std::min<std::size_t>(size - 6, sizeof f.data));
  (void)hal::classify(map, f);
  hal::CommandFrame c;
  if (hal::decode_command(map, f, c)) {
    if (f.len != 8) breach("can_frame", "decoded a command whose DLC is not 8");
    if (!std::isfinite(c.voltage) || std::abs(c.voltage) > 32.768) breach("can_frame", "command voltage");
  }
  hal::MeasurementFrame m;
  if (hal::decode_measurement(map, f, m)) {
    if (f.len != 8) breach("can_frame", "decoded a measurement whose DLC is not 8");
    if (m.pitch_rate_rad_s && !std::isfinite(*m.pitch_rate_rad_s)) breach("can_frame", "rate not finite");
    if (!std::isfinite(hal::counts_to_rad(map, m.pitch_counts))) breach("can_frame", "pitch not finite");
  }
  hal::HeartbeatFrame h;
  if (hal::decode_heartbeat(map, f, h) && f.len != 8)
    breach("can_frame", "decoded a heartbeat whose DLC is not 8");
  return 0;
}

int recording_reader(const std::uint8_t* data, std::size_t size) {
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  try {
    const auto rec = daemon::read_binary_recording(in, "fuzz.bin");
    if (rec.torn_bytes >= sizeof(daemon::BinaryRecord)) breach("recording", "torn tail of a whole record");
    if (rec.records.size() * sizeof(daemon::BinaryRecord) + rec.torn_bytes > size)
      breach("recording", "more records than bytes");
  } catch (const std::runtime_error&) {
  } catch (const std::exception& e) {
    breach("recording", e.what());  // the reader promises std::runtime_error only
  }
  return 0;
}

Entry find_target(std::string_view name) {
  if (name == "config") return config_reader;
  if (name == "safetensors") return safetensors;
  if (name == "control_request") return control_request;
  if (name == "can_frame") return can_frame;
  if (name == "recording") return recording_reader;
  return nullptr;
}

}  // namespace aero2::fuzz
