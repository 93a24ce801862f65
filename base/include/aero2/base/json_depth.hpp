// A guard for JSON from outside the process (control-socket requests, safetensors headers): the nesting depth
// without parsing, so that a hostile "[[[[…" is refused before a recursive parser can exhaust the stack.
#pragma once

#include <string_view>

namespace aero2::base {

// Nesting depth of a JSON text ([ and { outside strings). Stops counting at limit + 1.
int json_nesting_depth(std::string_view text, int limit = 32) noexcept;

}  // namespace aero2::base
