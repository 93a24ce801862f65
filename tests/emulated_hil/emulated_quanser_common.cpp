// An emulated libquanser_common: only msg_get_error_messageA, which Quanser's SDK exports from its common
// runtime library rather than from libhil. libhil_common.so (the emulated libhil without its own copy)
// depends on it, so the backend's look-up through libhil's dependencies is tested.
#include "emulated_hil_errors.hpp"

extern "C" __attribute__((visibility("default"))) aero2::hil::t_int msg_get_error_messageA(
    const char* /*locale*/, aero2::hil::t_error code, char* buffer, std::size_t length) {
  return aero2::hil_emu::error_text(code, "emulated libquanser_common", buffer, length);
}
