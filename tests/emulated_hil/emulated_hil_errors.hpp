// The emulated libhil's error codes and their texts, shared by the emulated libhil and the emulated
// libquanser_common (which exports msg_get_error_messageA, as Quanser's common runtime library does).
#pragma once

#include <cstddef>
#include <cstdio>

#include "aero2/hal/hil_api.hpp"

namespace aero2::hil_emu {

using hil::t_error;

enum : t_error {
  kErrOpenInjected = -10001,
  kErrReadInjected = -10002,
  kErrProtected = -10003,
  kErrDisconnected = -10004,
  kErrChannel = -10005,
  kErrCard = -10006,
  kErrBusy = -10007,
  kErrBoardType = -10008,
  kErrConfig = -10009,
  kErrWatchdogNotStarted = -10010,
  kErrTask = -10012,
  kErrOverflow = -10013,
  // Quanser's own numbers where the backend tells the error apart (hil_api.hpp, aero2::hil::errors).
  kErrNothingToClear = aero2::hil::errors::kWatchdogClear,
  kErrWriteNotSupported = aero2::hil::errors::kWriteNotSupported,
  kErrOtherExpirationNotSupported = aero2::hil::errors::kOtherExpirationNotSupported,
  kErrClearFailed = -10014,
};

// Writes "<origin>: <text>" into buffer; 0, or -1 for an unknown code (with a generic text).
inline int error_text(t_error code, const char* origin, char* buffer, std::size_t length) {
  if (buffer == nullptr || length == 0) return -1;
  const char* text = nullptr;
  switch (code) {
    case kErrOpenInjected:
      text = "the board could not be opened (injected open failure)";
      break;
    case kErrReadInjected:
      text = "a USB read transfer failed (injected read error)";
      break;
    case kErrProtected:
      text = "the watchdog has expired; outputs are protected until hil_watchdog_clear";
      break;
    case kErrDisconnected:
      text = "the device was disconnected (injected unplug)";
      break;
    case kErrChannel:
      text = "invalid channel for quanser_aero2_usb";
      break;
    case kErrCard:
      text = "invalid card handle (the board is not open)";
      break;
    case kErrBusy:
      text = "the board is already open";
      break;
    case kErrBoardType:
      text = "unknown board type (only quanser_aero2_usb is emulated)";
      break;
    case kErrWatchdogNotStarted:
      text = "the watchdog was not started";
      break;
    case kErrNothingToClear:
      text = "the watchdog has not expired: nothing to clear";
      break;
    case kErrTask:
      text = "invalid task, task arguments or task state";
      break;
    case kErrOverflow:
      text = "the task's buffer overflowed (BUFFER_MODE_ERROR_ON_OVERFLOW)";
      break;
    case kErrWriteNotSupported:
      text = "hil_write is not supported by this board (injected)";
      break;
    case kErrOtherExpirationNotSupported:
      text = "the board does not support expiration states for other outputs (injected)";
      break;
    case kErrClearFailed:
      text = "the watchdog could not be cleared (injected)";
      break;
    default:
      break;
  }
  if (text == nullptr) {
    std::snprintf(buffer, length, "%s: unknown error %d", origin, static_cast<int>(code));
    return -1;
  }
  std::snprintf(buffer, length, "%s: %s", origin, text);
  return 0;
}

}  // namespace aero2::hil_emu
