#include "aero2/hal/aero2_hil_library.hpp"

#include <dlfcn.h>

#include <cstdio>
#include <cstring>
#include <filesystem>

#include "aero2/hal/backend.hpp"

namespace aero2::hal {

namespace {

constexpr const char* kNames[] = {
    "hil_open",
    "hil_close",
    "hil_read_encoder",
    "hil_read_analog",
    "hil_read_other",
    "hil_write_analog",
    "hil_write_digital",
    "hil_write_other",
    "hil_set_encoder_counts",
    "hil_watchdog_set_analog_expiration_state",
    "hil_watchdog_set_digital_expiration_state",
    "hil_watchdog_set_other_expiration_state",
    "hil_watchdog_start",
    "hil_watchdog_reload",
    "hil_watchdog_stop",
    "hil_watchdog_clear",
    "hil_read",
    "hil_write",
    "hil_task_create_reader",
    "hil_task_set_buffer_overflow_mode",
    "hil_task_get_buffer_overflows",
    "hil_task_start",
    "hil_task_read",
    "hil_task_stop",
    "hil_task_delete",
};

constexpr const char* kErrorTextSymbol = "msg_get_error_messageA";

// The one sentence every "SDK missing or wrong" message ends with.
constexpr const char* kInstallSdk =
    "The aero2 backend needs Quanser's current SDK for Linux (the `quanser-sdk` package from Quanser's apt "
    "repository; the older hil_sdk_linux does not support the Aero 2): install it on this machine and point "
    "aero2.library at its libhil.so, or run with backend: sim. See docs/bench.md.";

template <typename Fn>
void resolve(void* handle, const std::string& path, const char* name, Fn& slot) {
  dlerror();  // clear a stale error so the one read below belongs to this lookup
  void* symbol = dlsym(handle, name);
  if (symbol == nullptr) {
    const char* why = dlerror();
    throw Error("aero2: the HIL library '" + path + "' has no function " + name + " (" +
                (why != nullptr ? why : "null symbol") +
                "): it is not Quanser's libhil or its SDK is too old. " + kInstallSdk);
  }
  // POSIX guarantees that a data pointer from dlsym converts to a function pointer.
  slot = reinterpret_cast<Fn>(symbol);
}

void* lookup(void* handle, const char* name) noexcept {
  dlerror();
  return dlsym(handle, name);
}

}  // namespace

const char* const* HilLibrary::function_names(std::size_t& count) noexcept {
  count = sizeof kNames / sizeof kNames[0];
  return kNames;
}

HilLibrary::HilLibrary(const std::string& path) : path_(path) {
  // RTLD_NOW: a libhil whose own dependencies (libquanser_runtime, libquanser_common) are missing fails here,
  // at configure time, rather than at the first call in the loop. RTLD_LOCAL keeps its symbols private.
  handle_ = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle_ == nullptr) {
    const char* why = dlerror();
    throw Error("aero2: cannot load libhil, Quanser's HIL library ('" + path +
                "': " + (why != nullptr ? why : "unknown dlopen error") + "). " + kInstallSdk);
  }
  try {
    resolve(handle_, path_, kNames[0], fn_.open);
    resolve(handle_, path_, kNames[1], fn_.close);
    resolve(handle_, path_, kNames[2], fn_.read_encoder);
    resolve(handle_, path_, kNames[3], fn_.read_analog);
    resolve(handle_, path_, kNames[4], fn_.read_other);
    resolve(handle_, path_, kNames[5], fn_.write_analog);
    resolve(handle_, path_, kNames[6], fn_.write_digital);
    resolve(handle_, path_, kNames[7], fn_.write_other);
    resolve(handle_, path_, kNames[8], fn_.set_encoder_counts);
    resolve(handle_, path_, kNames[9], fn_.watchdog_set_analog_expiration_state);
    resolve(handle_, path_, kNames[10], fn_.watchdog_set_digital_expiration_state);
    resolve(handle_, path_, kNames[11], fn_.watchdog_set_other_expiration_state);
    resolve(handle_, path_, kNames[12], fn_.watchdog_start);
    resolve(handle_, path_, kNames[13], fn_.watchdog_reload);
    resolve(handle_, path_, kNames[14], fn_.watchdog_stop);
    resolve(handle_, path_, kNames[15], fn_.watchdog_clear);
    resolve(handle_, path_, kNames[16], fn_.read);
    resolve(handle_, path_, kNames[17], fn_.write);
    resolve(handle_, path_, kNames[18], fn_.task_create_reader);
    resolve(handle_, path_, kNames[19], fn_.task_set_buffer_overflow_mode);
    resolve(handle_, path_, kNames[20], fn_.task_get_buffer_overflows);
    resolve(handle_, path_, kNames[21], fn_.task_start);
    resolve(handle_, path_, kNames[22], fn_.task_read);
    resolve(handle_, path_, kNames[23], fn_.task_stop);
    resolve(handle_, path_, kNames[24], fn_.task_delete);
  } catch (...) {
    dlclose(handle_);
    handle_ = nullptr;
    throw;
  }
  resolve_error_text();
}

void HilLibrary::resolve_error_text() {
  // 1. libhil and its dependency tree (dlsym on a dlopen handle searches both).
  if (void* s = lookup(handle_, kErrorTextSymbol)) {
    fn_.get_error_message = reinterpret_cast<hil::msg_get_error_messageA_fn>(s);
    error_text_source_ = "libhil";
    return;
  }
  // 2. Quanser's common runtime library: already in the process (libhil may load it itself), then next to
  //    libhil when libhil was given as a path, then wherever the dynamic loader finds it.
  std::string candidates[3] = {kCommonLibrary, "", kCommonLibrary};
  if (path_.find('/') != std::string::npos)
    candidates[1] = (std::filesystem::path(path_).parent_path() / kCommonLibrary).string();
  for (int i = 0; i < 3; ++i) {
    if (candidates[i].empty()) continue;
    void* h = dlopen(candidates[i].c_str(), RTLD_NOW | RTLD_LOCAL | (i == 0 ? RTLD_NOLOAD : 0));
    if (h == nullptr) continue;
    if (void* s = lookup(h, kErrorTextSymbol)) {
      fn_.get_error_message = reinterpret_cast<hil::msg_get_error_messageA_fn>(s);
      error_text_source_ = candidates[i];
      common_handle_ = h;  // a NOLOAD handle holds a reference too: released in the destructor
      return;
    }
    dlclose(h);
  }
  // 3. None: error_text() gives the numeric code.
}

HilLibrary::~HilLibrary() {
  if (common_handle_ != nullptr) dlclose(common_handle_);
  if (handle_ != nullptr) dlclose(handle_);
}

void HilLibrary::error_text(hil::t_error code, char* buffer, std::size_t length) const noexcept {
  if (length == 0) return;
  buffer[0] = '\0';
  if (fn_.get_error_message != nullptr) {
    const hil::t_int rc = fn_.get_error_message(nullptr, code, buffer, length);
    buffer[length - 1] = '\0';
    if (rc >= 0 && buffer[0] != '\0') return;
    std::snprintf(buffer, length, "HIL error %d (libhil gave no text)", static_cast<int>(code));
    return;
  }
  std::snprintf(buffer, length, "HIL error %d (no %s in libhil or %s: numeric code only)",
                static_cast<int>(code), kErrorTextSymbol, kCommonLibrary);
}

}  // namespace aero2::hal
