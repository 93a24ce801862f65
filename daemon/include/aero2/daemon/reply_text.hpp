// aero2ctl's readable output: a control-socket reply (docs/protocol.md) as aligned "key: value" lines with
// units, for a person at a terminal. `aero2ctl --json` prints the raw reply instead (for scripts).
// Pure functions of the reply (tests/test_reply_text.cpp). Not real-time code.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace aero2::daemon {

// The `status` reply: state, controller, plant values, fault, profile, loop timing, real-time set-up,
// telemetry, recording, control socket.
std::string status_text(const nlohmann::json& status);
// Any other reply: its fields (but "ok" and "id") one a line; a key's unit suffix (_deg, _s, _v, _us)
// becomes the unit after the value. An error reply: "error: <message>".
std::string reply_text(const nlohmann::json& reply);
// The `aero2ctl listen` summary.
std::string listen_text(const nlohmann::json& summary);

}  // namespace aero2::daemon
