// libhil loaded at run time: the table of every HIL function the aero2 backend calls, resolved up front.
//
// Quanser's SDK cannot be installed on our build and CI machines, so nothing links against it: the project
// builds, runs and tests without it, and only `backend: aero2` needs it, at configure time.
#pragma once

#include <string>

#include "aero2/hal/hil_api.hpp"

namespace aero2::hal {

struct HilFunctions {
  hil::hil_open_fn open = nullptr;
  hil::hil_close_fn close = nullptr;
  hil::hil_read_encoder_fn read_encoder = nullptr;
  hil::hil_read_analog_fn read_analog = nullptr;
  hil::hil_read_other_fn read_other = nullptr;
  hil::hil_write_analog_fn write_analog = nullptr;
  hil::hil_write_digital_fn write_digital = nullptr;
  hil::hil_write_other_fn write_other = nullptr;
  hil::hil_set_encoder_counts_fn set_encoder_counts = nullptr;
  hil::hil_watchdog_set_analog_expiration_state_fn watchdog_set_analog_expiration_state = nullptr;
  hil::hil_watchdog_set_digital_expiration_state_fn watchdog_set_digital_expiration_state = nullptr;
  hil::hil_watchdog_set_other_expiration_state_fn watchdog_set_other_expiration_state = nullptr;
  hil::hil_watchdog_start_fn watchdog_start = nullptr;
  hil::hil_watchdog_reload_fn watchdog_reload = nullptr;
  hil::hil_watchdog_stop_fn watchdog_stop = nullptr;
  hil::hil_watchdog_clear_fn watchdog_clear = nullptr;
  hil::hil_read_fn read = nullptr;
  hil::hil_write_fn write = nullptr;
  hil::hil_task_create_reader_fn task_create_reader = nullptr;
  hil::hil_task_set_buffer_overflow_mode_fn task_set_buffer_overflow_mode = nullptr;
  hil::hil_task_get_buffer_overflows_fn task_get_buffer_overflows = nullptr;
  hil::hil_task_start_fn task_start = nullptr;
  hil::hil_task_read_fn task_read = nullptr;
  hil::hil_task_stop_fn task_stop = nullptr;
  hil::hil_task_delete_fn task_delete = nullptr;
  // Optional: null when neither libhil nor Quanser's common runtime library exports it (errors then carry
  // their numeric code only).
  hil::msg_get_error_messageA_fn get_error_message = nullptr;
};

class HilLibrary {
 public:
  // dlopen()s the library (a bare name is searched by the dynamic loader, a path is used as is) and resolves
  // every function. Throws hal::Error naming libhil and how to install Quanser's SDK (`quanser-sdk`) when the
  // library cannot be loaded, or naming the first missing function. msg_get_error_messageA is looked up in
  // libhil (and its dependencies), then in Quanser's common runtime library (kCommonLibrary: already loaded,
  // then next to libhil, then by the loader's search); without it the library still loads. Not real-time
  // safe.
  explicit HilLibrary(const std::string& path);
  ~HilLibrary();
  HilLibrary(const HilLibrary&) = delete;
  HilLibrary& operator=(const HilLibrary&) = delete;

  const HilFunctions& fn() const noexcept { return fn_; }
  const std::string& path() const noexcept { return path_; }

  // Quanser's text for an error code into buffer (NUL-terminated, truncated); a fallback text when the
  // library has none. Real-time safe as far as libhil's message lookup is (no allocation here).
  void error_text(hil::t_error code, char* buffer, std::size_t length) const noexcept;

  // The names this backend requires, in resolution order (for tests and the docs; msg_get_error_messageA is
  // not among them: it is optional).
  static const char* const* function_names(std::size_t& count) noexcept;

  // Where msg_get_error_messageA came from: "libhil" (libhil or its dependency tree), the file name of
  // Quanser's common runtime library, or "" when there is none.
  const std::string& error_text_source() const noexcept { return error_text_source_; }

  // Quanser's common runtime library, which exports msg_get_error_messageA in Quanser's SDK for Linux.
  static constexpr const char* kCommonLibrary = "libquanser_common.so";

 private:
  void resolve_error_text();

  std::string path_;
  void* handle_ = nullptr;
  void* common_handle_ = nullptr;  // only when opened here (not when libhil already pulled it in)
  HilFunctions fn_;
  std::string error_text_source_;
};

}  // namespace aero2::hal
