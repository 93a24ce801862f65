#include "aero2/hal/backend.hpp"

#include <cstdarg>
#include <cstdio>

namespace aero2::hal {

void Fault::set(FaultCode c, const char* format, ...) noexcept {
  code = c;
  va_list args;
  va_start(args, format);
  std::vsnprintf(text.data(), text.size(), format, args);
  va_end(args);
}

const char* to_string(FaultCode code) noexcept {
  switch (code) {
    case FaultCode::none:
      return "none";
    case FaultCode::device_error:
      return "device_error";
    case FaultCode::device_lost:
      return "device_lost";
    case FaultCode::watchdog_expired:
      return "watchdog_expired";
    case FaultCode::over_current:
      return "over_current";
    case FaultCode::pitch_limit:
      return "pitch_limit";
    case FaultCode::invalid_command:
      return "invalid_command";
    case FaultCode::controller_error:
      return "controller_error";
    case FaultCode::requested:
      return "requested";
  }
  return "unknown";
}

}  // namespace aero2::hal
