// SocketCAN (CAN_RAW) link. Each way opening can fail gets its own one-line message with the fix, because a
// missing vcan module or an interface left down is the usual first-day problem on a bench or in a container.
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <net/if_arp.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "aero2/can/can_link.hpp"

namespace aero2::hal {

namespace {
std::string errno_text(int err) {
  const char* d = strerrordesc_np(err);
  return d != nullptr ? d : ("errno " + std::to_string(err));
}
}  // namespace

std::string socketcan_error_message(const std::string& interface, SocketCanStep step, int err) {
  const std::string& i = interface;
  switch (step) {
    case SocketCanStep::socket:
      if (err == EAFNOSUPPORT || err == EPROTONOSUPPORT) {
        return "can: " + i +
               ": the kernel has no CAN support (socket(PF_CAN, SOCK_RAW, CAN_RAW): " + errno_text(err) +
               "): load it with `modprobe can can_raw vcan` (in a container: on the host), " +
               "or set can.link: seqpacket";
      }
      return "can: " + i + ": socket(PF_CAN, SOCK_RAW, CAN_RAW) failed: " + errno_text(err);
    case SocketCanStep::interface_index:
      if (err == ENODEV) {
        return "can: no interface named '" + i + "': create a virtual one with `ip link add dev " + i +
               " type vcan && ip link set up " + i + "` (a real adapter: check `ip -details link show`)";
      }
      return "can: " + i + ": cannot look up the interface: " + errno_text(err);
    case SocketCanStep::interface_flags:
      if (err == ENETDOWN) {
        return "can: interface " + i + " is down: bring it up with `ip link set up " + i +
               "` (a real adapter: `ip link set " + i + " up type can bitrate 500000`)";
      }
      return "can: " + i + ": cannot read the interface flags: " + errno_text(err);
    case SocketCanStep::not_can:
      return "can: interface " + i +
             " is not a CAN interface: name a CAN or vcan interface in can.interface " +
             "(list them with `ip -details link show type can; ip link show type vcan`)";
    case SocketCanStep::bind:
      if (err == ENODEV) {
        return "can: no interface named '" + i + "': create a virtual one with `ip link add dev " + i +
               " type vcan && ip link set up " + i + "`";
      }
      if (err == ENETDOWN)
        return socketcan_error_message(interface, SocketCanStep::interface_flags, ENETDOWN);
      return "can: " + i + ": bind failed: " + errno_text(err);
  }
  return "can: " + i + ": " + errno_text(err);
}

SocketCanLink::SocketCanLink(int fd, const std::string& interface, const std::vector<canid_t>& accept)
    : CanLink(fd, interface, accept, /*accept_error_frames=*/true) {}

std::unique_ptr<SocketCanLink> SocketCanLink::open(const std::string& interface,
                                                   const std::vector<canid_t>& accept) {
  if (interface.empty() || interface.size() >= IFNAMSIZ) {
    throw CanLinkError("can: interface name '" + interface + "' must be 1.." + std::to_string(IFNAMSIZ - 1) +
                       " characters");
  }
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) throw CanLinkError(socketcan_error_message(interface, SocketCanStep::socket, errno));
  auto fail = [&](SocketCanStep step, int err) {
    ::close(fd);
    throw CanLinkError(socketcan_error_message(interface, step, err));
  };

  ifreq ifr{};
  std::memcpy(ifr.ifr_name, interface.c_str(), interface.size() + 1);
  if (::ioctl(fd, SIOCGIFINDEX, &ifr) != 0) fail(SocketCanStep::interface_index, errno);
  const int index = ifr.ifr_ifindex;
  if (::ioctl(fd, SIOCGIFHWADDR, &ifr) == 0 && ifr.ifr_hwaddr.sa_family != ARPHRD_CAN)
    fail(SocketCanStep::not_can, 0);
  if (::ioctl(fd, SIOCGIFFLAGS, &ifr) != 0) fail(SocketCanStep::interface_flags, errno);
  if ((ifr.ifr_flags & IFF_UP) == 0) fail(SocketCanStep::interface_flags, ENETDOWN);

  // The kernel filter: exactly our data frames (the mask includes the EFF and RTR bits, so a remote request
  // or the other id format never matches).
  std::vector<can_filter> filters;
  for (canid_t id : accept) {
    const canid_t mask = (id & CAN_EFF_FLAG) != 0 ? (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_EFF_MASK)
                                                  : (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_SFF_MASK);
    filters.push_back(can_filter{id, mask});
  }
  if (::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters.data(),
                   static_cast<socklen_t>(filters.size() * sizeof(can_filter))) != 0) {
    fail(SocketCanStep::bind, errno);
  }
  // Bus-off and controller problems arrive as error frames: the backend trips on them.
  const can_err_mask_t err_mask = CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED;
  (void)::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof err_mask);
  const int on = 1;
  (void)::setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on);

  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = index;
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0)
    fail(SocketCanStep::bind, errno);
  return std::unique_ptr<SocketCanLink>(new SocketCanLink(fd, interface, accept));
}

}  // namespace aero2::hal
