// The Aero 2 on the USB bus, seen through libusb-1.0: a presence check before the board is opened, and a
// hot-unplug watch while it runs.
//
// libhil talks to the board; libusb is used only to look at the bus, never to open the device. The hotplug
// events arrive on a non-RT thread of this monitor, which only sets an atomic flag that the backend's RT
// read() checks every tick, so an unplug reaches the safe stop within one base tick.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <thread>

struct libusb_context;

namespace aero2::hal {

struct UsbId {
  std::uint16_t vendor = 0;
  std::uint16_t product = 0;
};

// "1234:abcd", the way lsusb prints it.
std::string to_string(const UsbId& id);

class UsbDeviceMonitor {
 public:
  // Initialises libusb, registers the hot-unplug callback for `id`, checks that such a device is present
  // and starts the event thread. On unplug it stores true into *lost (release order). Throws hal::Error with
  // the cause and what to do (libusb unavailable, placeholder id, device absent: the `lsusb` hint).
  // Not real-time safe.
  UsbDeviceMonitor(const UsbId& id, std::atomic<bool>* lost);
  // Stops the event thread and releases libusb. Not real-time safe.
  ~UsbDeviceMonitor();
  UsbDeviceMonitor(const UsbDeviceMonitor&) = delete;
  UsbDeviceMonitor& operator=(const UsbDeviceMonitor&) = delete;

  const UsbId& id() const noexcept { return id_; }

 private:
  void run() noexcept;
  void release() noexcept;

  UsbId id_;
  std::atomic<bool>* lost_;
  libusb_context* ctx_ = nullptr;
  int callback_handle_ = 0;
  bool callback_registered_ = false;
  std::atomic<bool> stop_{false};
  std::thread thread_;

  // The libusb callback (C linkage-compatible static member).
  friend struct UsbHotplugTrampoline;
};

}  // namespace aero2::hal
