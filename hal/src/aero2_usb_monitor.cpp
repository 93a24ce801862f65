#include "aero2/hal/aero2_usb_monitor.hpp"

#include <libusb.h>
#include <pthread.h>
#include <sys/time.h>

#include <cstdio>
#include <vector>

#include "aero2/base/rt_thread.hpp"
#include "aero2/hal/backend.hpp"

namespace aero2::hal {

std::string to_string(const UsbId& id) {
  char text[16];
  std::snprintf(text, sizeof text, "%04x:%04x", id.vendor, id.product);
  return text;
}

struct UsbHotplugTrampoline {
  static int LIBUSB_CALL on_event(libusb_context* /*ctx*/, libusb_device* /*device*/,
                                  libusb_hotplug_event event, void* user_data) {
    auto* self = static_cast<UsbDeviceMonitor*>(user_data);
    if (event == LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT) self->lost_->store(true, std::memory_order_release);
    return 0;  // stay registered
  }
};

namespace {

std::string libusb_text(int rc) {
  return std::string(libusb_error_name(rc)) + ": " + libusb_strerror(rc);
}

}  // namespace

UsbDeviceMonitor::UsbDeviceMonitor(const UsbId& id, std::atomic<bool>* lost) : id_(id), lost_(lost) {
  if (id_.vendor == 0 && id_.product == 0) {
    throw Error(
        "aero2: aero2.usb.vid/pid is 0000:0000, the placeholder of the shipped configuration: plug in the "
        "Aero 2, "
        "run `lsusb`, find its line (ID vvvv:pppp) and put the two numbers in aero2.usb.vid and "
        "aero2.usb.pid "
        "(docs/bench.md), or set aero2.usb.check: false");
  }
  const int rc = libusb_init(&ctx_);
  if (rc != 0) {
    ctx_ = nullptr;
    throw Error(
        "aero2: libusb_init failed (" + libusb_text(rc) + ") looking for the Aero 2 (USB " + to_string(id_) +
        "): this machine gives no access to USB devices (no /dev/bus/usb, e.g. inside a container). Run "
        "on the bench host, or set aero2.usb.check: false to skip the Aero 2 presence check and the "
        "hot-unplug stop");
  }
  try {
    if (libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG) == 0) {
      throw Error(
          "aero2: this libusb has no hotplug support, so an unplugged Aero 2 could not be detected at "
          "once; set aero2.usb.check: false to run without the hot-unplug stop");
    }
    // Register before looking, so an unplug between the check and the start of the thread is not missed.
    const int reg = libusb_hotplug_register_callback(
        ctx_, LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT, LIBUSB_HOTPLUG_NO_FLAGS, id_.vendor, id_.product,
        LIBUSB_HOTPLUG_MATCH_ANY, &UsbHotplugTrampoline::on_event, this, &callback_handle_);
    if (reg != LIBUSB_SUCCESS) {
      throw Error("aero2: cannot watch USB hot-unplug (libusb_hotplug_register_callback: " +
                  libusb_text(reg) + "); set aero2.usb.check: false to run without the hot-unplug stop");
    }
    callback_registered_ = true;

    libusb_device** list = nullptr;
    const ssize_t n = libusb_get_device_list(ctx_, &list);
    if (n < 0) {
      throw Error(
          "aero2: cannot list USB devices (libusb_get_device_list: " + libusb_text(static_cast<int>(n)) +
          "); set aero2.usb.check: false to skip the presence check");
    }
    bool present = false;
    std::vector<std::string> seen;
    for (ssize_t i = 0; i < n; ++i) {
      libusb_device_descriptor desc{};
      if (libusb_get_device_descriptor(list[i], &desc) != 0) continue;
      if (desc.idVendor == id_.vendor && desc.idProduct == id_.product) present = true;
      seen.push_back(to_string(UsbId{desc.idVendor, desc.idProduct}));
    }
    libusb_free_device_list(list, 1);
    if (!present) {
      std::string listed;
      for (std::size_t i = 0; i < seen.size() && i < 12; ++i) listed += (i == 0 ? "" : " ") + seen[i];
      throw Error(
          "aero2: no USB device " + to_string(id_) +
          " (aero2.usb.vid:pid) is present. Is the Aero 2 plugged in and switched on? Run `lsusb` to see "
          "the connected devices and the Aero 2's ID vvvv:pppp, and put it in aero2.usb. Devices seen: " +
          (listed.empty() ? std::string("none") : listed));
    }
    thread_ = std::thread([this] { run(); });
  } catch (...) {
    release();
    throw;
  }
}

UsbDeviceMonitor::~UsbDeviceMonitor() {
  stop_.store(true, std::memory_order_release);
  release();
}

void UsbDeviceMonitor::run() noexcept {
  base::name_thread(pthread_self(), "aero2-usb");
  while (!stop_.load(std::memory_order_acquire)) {
    // A bounded wait so that stop_ is seen within 100 ms even if no event ever comes.
    timeval tv{0, 100000};
    (void)libusb_handle_events_timeout_completed(ctx_, &tv, nullptr);
  }
}

void UsbDeviceMonitor::release() noexcept {
  stop_.store(true, std::memory_order_release);
  if (callback_registered_) {
    // Deregistering also wakes a thread blocked in libusb_handle_events.
    libusb_hotplug_deregister_callback(ctx_, callback_handle_);
    callback_registered_ = false;
  }
  if (thread_.joinable()) thread_.join();
  if (ctx_ != nullptr) {
    libusb_exit(ctx_);
    ctx_ = nullptr;
  }
}

}  // namespace aero2::hal
