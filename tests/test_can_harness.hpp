// Shared pieces of the CAN tests: a plant node on its own thread, the protocol run through the CAN backend,
// and the check whether this machine has a usable vcan interface.
#pragma once

#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <memory>
#include <string>
#include <thread>

#include "aero2/hal/can_backend.hpp"
#include "aero2/rt/virtual_run.hpp"
#include "aero2/sim/can_plant_node.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::test {

// The paper's configuration (configs/sim.yaml) with a lockstep can: section.
inline config::SystemConfig can_test_config() {
  auto c = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  c.can.timing = hal::CanTiming::lockstep;
  c.can.plant.period_s = c.loop.base_period_s;
  c.can.map.pitch_counts_per_rev = c.sim.plant.encoder_counts_per_rev;
  // A loaded 2-core CI machine can deschedule the plant thread for a long time: generous, still bounded.
  c.can.lockstep_timeout_ms = 5000;
  c.can.link.connect_timeout_ms = 5000;
  return c;
}

// A CanPlantNode serving one link on its own thread; stops and joins on destruction.
class PlantThread {
 public:
  PlantThread(const hal::CanParams& can, const sim::PlantParams& plant, std::unique_ptr<hal::CanLink> link)
      : node_(can, plant), link_(std::move(link)) {
    thread_ = std::thread([this]() { end_ = node_.serve(*link_, stop_); });
  }
  ~PlantThread() { stop(); }
  PlantThread(const PlantThread&) = delete;
  PlantThread& operator=(const PlantThread&) = delete;

  void stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
  }
  sim::CanPlantNode& node() { return node_; }
  sim::CanPlantNode::End end() const { return end_; }

 private:
  sim::CanPlantNode node_;
  std::unique_ptr<hal::CanLink> link_;
  std::atomic<bool> stop_{false};
  sim::CanPlantNode::End end_ = sim::CanPlantNode::End::stopped;
  std::thread thread_;
};

// One protocol segment (LQI) through a backend, like eval::run_protocol_segment but with any backend.
inline rt::VirtualRunResult run_segment(const config::SystemConfig& config, hal::Backend& backend,
                                        const rt::ReferenceProfile& profile) {
  auto ctrl = config::make_controller(config, "lqi");
  ctrl->prepare(ctl::ExecutionMode::virtual_clock);
  ctl::Controller* slots[] = {ctrl.get()};
  rt::ControlLoop loop(config.loop, backend, slots, 0);
  backend.configure();
  backend.activate();
  rt::VirtualRunResult result = rt::run_virtual(loop, profile);
  backend.deactivate();
  backend.cleanup();
  return result;
}

// Whether socket(PF_CAN) works and the interface exists and is up; why not otherwise.
inline bool vcan_usable(const std::string& iface, std::string& why) {
  const int fd = ::socket(PF_CAN, SOCK_RAW, 1 /* CAN_RAW */);
  if (fd < 0) {
    why = std::string("no kernel CAN support here (socket(PF_CAN): ") + std::strerror(errno) +
          "); on a machine with it: modprobe vcan && ip link add dev " + iface +
          " type vcan && ip link set up " + iface;
    return false;
  }
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, iface.c_str(), IFNAMSIZ - 1);
  const bool exists = ::ioctl(fd, SIOCGIFFLAGS, &ifr) == 0;
  ::close(fd);
  if (!exists) {
    why = "no interface " + iface + " (ip link add dev " + iface + " type vcan && ip link set up " + iface +
          ")";
    return false;
  }
  if ((ifr.ifr_flags & IFF_UP) == 0) {
    why = iface + " is down (ip link set up " + iface + ")";
    return false;
  }
  return true;
}

}  // namespace aero2::test
