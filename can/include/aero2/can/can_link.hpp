// The frame I/O under the CAN backend and the plant node: a small link interface that carries struct
// can_frame records, with two implementations.
//
//   SocketCanLink   a CAN_RAW socket bound to an interface (vcan0, can0), with a kernel receive filter,
//                   error frames for bus-off, and receive timestamps (SO_TIMESTAMPNS).
//   SeqpacketLink   an AF_UNIX SOCK_SEQPACKET socket carrying the same 16-byte can_frame records, one record
//                   per packet, with the same filter applied in software and the same timestamps. It is a
//                   socketpair() end (in-process tests, a forked child) or a connection to a named socket at
//                   a filesystem path (aero2-plant listens, the backend connects), so the whole stack can be
//                   tested on machines without kernel CAN support.
//
// Opening a link is not real-time safe (it may throw CanLinkError with a one-line cause and fix). send(),
// receive() and wait_readable() are real-time safe: each is one non-blocking syscall (poll() for the wait),
// no allocation, no locking. Part of aero2_can: depends on the standard library and Linux headers only.
#pragma once

#include <linux/can.h>

#include <array>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace aero2::hal {

class CanLinkError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class LinkStatus : std::uint8_t {
  ok,
  empty,      // nothing to read now (receive), or the wait timed out (wait_readable)
  busy,       // the transmit queue is full (send): the frame was not sent
  closed,     // the peer closed the link (seqpacket), or it hung up
  malformed,  // a record that is not one can_frame (receive): dropped
  error,      // any other failure; last_error() has the errno
};

const char* to_string(LinkStatus s) noexcept;

struct ReceivedFrame {
  can_frame frame{};
  std::int64_t rx_time_ns = 0;  // CLOCK_REALTIME when the socket received it (SO_TIMESTAMPNS)
};

class CanLink {
 public:
  virtual ~CanLink();
  CanLink(const CanLink&) = delete;
  CanLink& operator=(const CanLink&) = delete;

  // What the link is, for messages: "vcan0", "seqpacket:/run/aero2/plant.sock", "seqpacket fd 7".
  const char* describe() const noexcept { return description_.c_str(); }

  // Sends one frame without blocking. Real-time safe.
  LinkStatus send(const can_frame& frame) noexcept;
  // Receives one frame that passes the filter without blocking (frames that do not are skipped). Real-time
  // safe.
  LinkStatus receive(ReceivedFrame& out) noexcept;
  // Waits at most timeout_ms for something to read: ok (readable), empty (timed out), closed (hung up) or
  // error. Real-time safe (poll()).
  LinkStatus wait_readable(int timeout_ms) noexcept;

  int fd() const noexcept { return fd_; }
  // errno of the last error status, 0 if none.
  int last_error() const noexcept { return last_error_; }
  // Frames the kernel dropped because the receive queue was full (SocketCAN's SO_RXQ_OVFL; 0 on seqpacket).
  std::uint32_t kernel_drops() const noexcept { return kernel_drops_; }
  // Records dropped as malformed since the link opened.
  std::uint64_t malformed_count() const noexcept { return malformed_; }

 protected:
  // Takes ownership of fd (non-blocking, timestamps on). accept: wire ids that pass the software filter
  // (at most kMaxFilter); error frames pass when accept_error_frames.
  CanLink(int fd, std::string description, const std::vector<canid_t>& accept, bool accept_error_frames);

 private:
  static constexpr std::size_t kMaxFilter = 8;
  bool passes(const can_frame& f) const noexcept;

  int fd_ = -1;
  std::string description_;
  std::array<canid_t, kMaxFilter> accept_{};
  std::size_t accept_count_ = 0;
  bool accept_error_frames_ = false;
  int last_error_ = 0;
  std::uint32_t kernel_drops_ = 0;
  std::uint64_t malformed_ = 0;
  alignas(8) std::array<unsigned char, 128> control_{};  // recvmsg ancillary data (timestamp, drop count)
};

// Why opening a SocketCAN interface failed, as the one-line message with the fix (exposed for tests: the
// machine running them may have no CAN to fail on).
enum class SocketCanStep : std::uint8_t { socket, interface_index, interface_flags, not_can, bind };
std::string socketcan_error_message(const std::string& interface, SocketCanStep step, int err);

class SocketCanLink final : public CanLink {
 public:
  // Opens a CAN_RAW socket on the interface with a kernel filter for the ids, bus-off error frames, receive
  // timestamps and drop counting. Throws CanLinkError with socketcan_error_message() on failure.
  static std::unique_ptr<SocketCanLink> open(const std::string& interface,
                                             const std::vector<canid_t>& accept);

 private:
  SocketCanLink(int fd, const std::string& interface, const std::vector<canid_t>& accept);
};

class SeqpacketLink final : public CanLink {
 public:
  // Wraps one end of socketpair(AF_UNIX, SOCK_SEQPACKET) (takes ownership of the fd).
  static std::unique_ptr<SeqpacketLink> adopt(int fd, const std::vector<canid_t>& accept,
                                              std::string description = {});
  // Connects to a named socket, retrying while nobody listens yet (ENOENT, ECONNREFUSED) for up to
  // timeout_ms. Throws CanLinkError.
  static std::unique_ptr<SeqpacketLink> connect(const std::string& path, const std::vector<canid_t>& accept,
                                                int timeout_ms);

 private:
  SeqpacketLink(int fd, std::string description, const std::vector<canid_t>& accept);
  friend class SeqpacketListener;
};

// A named AF_UNIX SOCK_SEQPACKET socket that accepts controllers one at a time (aero2-plant's side).
class SeqpacketListener {
 public:
  // Binds and listens at path; a stale socket file left by a killed process is replaced. Throws CanLinkError.
  explicit SeqpacketListener(const std::string& path);
  ~SeqpacketListener();
  SeqpacketListener(const SeqpacketListener&) = delete;
  SeqpacketListener& operator=(const SeqpacketListener&) = delete;

  // Waits at most timeout_ms (0: do not wait) for a controller; nullptr when none came. Not real-time safe.
  std::unique_ptr<SeqpacketLink> accept(const std::vector<canid_t>& accept, int timeout_ms);
  const std::string& path() const { return path_; }
  int fd() const { return fd_; }

 private:
  int fd_ = -1;
  std::string path_;
};

// A connected socketpair(AF_UNIX, SOCK_SEQPACKET), both ends non-blocking (close-on-exec unless inheritable).
// Throws CanLinkError.
std::array<int, 2> make_seqpacket_pair(bool inheritable = false);

}  // namespace aero2::hal
