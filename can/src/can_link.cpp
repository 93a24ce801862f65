#include "aero2/can/can_link.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <thread>

namespace aero2::hal {

namespace {

std::string errno_text(int err) {
  const char* d = strerrordesc_np(err);
  return d != nullptr ? d : ("errno " + std::to_string(err));
}

sockaddr_un unix_address(const std::string& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof(addr.sun_path)) {
    throw CanLinkError("can: seqpacket path '" + path + "' must be 1.." +
                       std::to_string(sizeof(addr.sun_path) - 1) + " characters");
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  return addr;
}

void enable_timestamps(int fd) {
  const int on = 1;
  // Best effort: a link without kernel timestamps falls back to the receive-time clock read.
  (void)::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
}

std::int64_t realtime_now_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);  // vDSO: no syscall
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace

const char* to_string(LinkStatus s) noexcept {
  switch (s) {
    case LinkStatus::ok:
      return "ok";
    case LinkStatus::empty:
      return "empty";
    case LinkStatus::busy:
      return "busy";
    case LinkStatus::closed:
      return "closed";
    case LinkStatus::malformed:
      return "malformed";
    case LinkStatus::error:
      return "error";
  }
  return "unknown";
}

CanLink::CanLink(int fd, std::string description, const std::vector<canid_t>& accept,
                 bool accept_error_frames)
    : fd_(fd), description_(std::move(description)), accept_error_frames_(accept_error_frames) {
  if (accept.size() > kMaxFilter) {
    ::close(fd_);
    throw CanLinkError("can: at most 8 receive ids per link");
  }
  for (canid_t id : accept) accept_[accept_count_++] = id;
  const int flags = ::fcntl(fd_, F_GETFL);
  if (flags < 0 || ::fcntl(fd_, F_SETFL, flags | O_NONBLOCK) < 0) {
    const int err = errno;
    ::close(fd_);
    throw CanLinkError("can: " + description_ + ": cannot make the socket non-blocking: " + errno_text(err));
  }
  enable_timestamps(fd_);
}

CanLink::~CanLink() {
  if (fd_ >= 0) ::close(fd_);
}

bool CanLink::passes(const can_frame& f) const noexcept {
  if ((f.can_id & CAN_ERR_FLAG) != 0) return accept_error_frames_;
  if ((f.can_id & CAN_RTR_FLAG) != 0) return false;
  const canid_t id = f.can_id & (CAN_EFF_FLAG | CAN_EFF_MASK);
  for (std::size_t i = 0; i < accept_count_; ++i) {
    if (accept_[i] == id) return true;
  }
  return false;
}

LinkStatus CanLink::send(const can_frame& frame) noexcept {
  const ssize_t n = ::send(fd_, &frame, sizeof frame, MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n == static_cast<ssize_t>(sizeof frame)) return LinkStatus::ok;
  if (n >= 0) {
    last_error_ = EMSGSIZE;
    return LinkStatus::error;
  }
  last_error_ = errno;
  switch (last_error_) {
    case EAGAIN:
    case ENOBUFS:
      return LinkStatus::busy;
    case EPIPE:
    case ECONNRESET:
    case ENOTCONN:
      return LinkStatus::closed;
    default:
      return LinkStatus::error;
  }
}

LinkStatus CanLink::receive(ReceivedFrame& out) noexcept {
  for (;;) {
    iovec iov{&out.frame, sizeof out.frame};
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control_.data();
    msg.msg_controllen = control_.size();
    const ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
    if (n < 0) {
      last_error_ = errno;
      if (last_error_ == EAGAIN) return LinkStatus::empty;
      if (last_error_ == EINTR) continue;
      if (last_error_ == ECONNRESET || last_error_ == ENOTCONN) return LinkStatus::closed;
      return LinkStatus::error;
    }
    // A seqpacket peer that closed reads as a zero-length record; no aero2 node sends empty records.
    if (n == 0) return LinkStatus::closed;
    if (n != static_cast<ssize_t>(sizeof out.frame) || (msg.msg_flags & MSG_TRUNC) != 0) {
      ++malformed_;
      return LinkStatus::malformed;
    }
    out.rx_time_ns = 0;
    for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
      if (c->cmsg_level != SOL_SOCKET) continue;
      if (c->cmsg_type == SCM_TIMESTAMPNS) {
        timespec ts{};
        std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
        out.rx_time_ns = static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
      } else if (c->cmsg_type == SO_RXQ_OVFL) {
        std::memcpy(&kernel_drops_, CMSG_DATA(c), sizeof kernel_drops_);
      }
    }
    if (out.rx_time_ns == 0) out.rx_time_ns = realtime_now_ns();
    if (passes(out.frame)) return LinkStatus::ok;
  }
}

LinkStatus CanLink::wait_readable(int timeout_ms) noexcept {
  pollfd p{fd_, POLLIN, 0};
  for (;;) {
    const int r = ::poll(&p, 1, timeout_ms);
    if (r > 0) {
      if ((p.revents & POLLIN) != 0) return LinkStatus::ok;
      if ((p.revents & (POLLHUP | POLLRDHUP)) != 0) return LinkStatus::closed;
      last_error_ = EIO;
      return LinkStatus::error;
    }
    if (r == 0) return LinkStatus::empty;
    if (errno == EINTR) continue;  // a signal: the caller bounds the total wait with its own deadline
    last_error_ = errno;
    return LinkStatus::error;
  }
}

// --- seqpacket
// ----------------------------------------------------------------------------------------------

SeqpacketLink::SeqpacketLink(int fd, std::string description, const std::vector<canid_t>& accept)
    : CanLink(fd, std::move(description), accept, /*accept_error_frames=*/false) {}

std::unique_ptr<SeqpacketLink> SeqpacketLink::adopt(int fd, const std::vector<canid_t>& accept,
                                                    std::string description) {
  int type = 0;
  socklen_t len = sizeof type;
  if (::getsockopt(fd, SOL_SOCKET, SO_TYPE, &type, &len) != 0 || type != SOCK_SEQPACKET) {
    throw CanLinkError("can: fd " + std::to_string(fd) + " is not an AF_UNIX SOCK_SEQPACKET socket");
  }
  if (description.empty()) description = "seqpacket fd " + std::to_string(fd);
  return std::unique_ptr<SeqpacketLink>(new SeqpacketLink(fd, std::move(description), accept));
}

std::unique_ptr<SeqpacketLink> SeqpacketLink::connect(const std::string& path,
                                                      const std::vector<canid_t>& accept, int timeout_ms) {
  const sockaddr_un addr = unix_address(path);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  for (;;) {
    const int fd = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
    if (fd < 0) throw CanLinkError("can: socket(AF_UNIX, SOCK_SEQPACKET): " + errno_text(errno));
    if (::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0) {
      return std::unique_ptr<SeqpacketLink>(new SeqpacketLink(fd, "seqpacket:" + path, accept));
    }
    const int err = errno;
    ::close(fd);
    const bool nobody_yet = err == ENOENT || err == ECONNREFUSED || err == EAGAIN;
    if (!nobody_yet || std::chrono::steady_clock::now() >= deadline) {
      throw CanLinkError("can: no plant listening at seqpacket:" + path + " (" + errno_text(err) +
                         ") after " + std::to_string(timeout_ms) + " ms: start `aero2-plant --seqpacket " +
                         path + " --config FILE` first");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

SeqpacketListener::SeqpacketListener(const std::string& path) : path_(path) {
  const sockaddr_un addr = unix_address(path);
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) {
    // Only a socket file is ours to replace (left behind by a killed plant); anything else is a mistake.
    if (!S_ISSOCK(st.st_mode)) throw CanLinkError("can: " + path + " exists and is not a socket");
    ::unlink(path.c_str());
  }
  fd_ = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw CanLinkError("can: socket(AF_UNIX, SOCK_SEQPACKET): " + errno_text(errno));
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0 || ::listen(fd_, 1) != 0) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    throw CanLinkError("can: cannot listen at seqpacket:" + path + ": " + errno_text(err));
  }
}

SeqpacketListener::~SeqpacketListener() {
  if (fd_ >= 0) {
    ::close(fd_);
    ::unlink(path_.c_str());
  }
}

std::unique_ptr<SeqpacketLink> SeqpacketListener::accept(const std::vector<canid_t>& accept, int timeout_ms) {
  pollfd p{fd_, POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r <= 0) return nullptr;
  const int fd = ::accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
  if (fd < 0) return nullptr;
  return std::unique_ptr<SeqpacketLink>(new SeqpacketLink(fd, "seqpacket:" + path_, accept));
}

std::array<int, 2> make_seqpacket_pair(bool inheritable) {
  int fds[2] = {-1, -1};
  const int type = SOCK_SEQPACKET | SOCK_NONBLOCK | (inheritable ? 0 : SOCK_CLOEXEC);
  if (::socketpair(AF_UNIX, type, 0, fds) != 0) {
    throw CanLinkError("can: socketpair(AF_UNIX, SOCK_SEQPACKET): " + errno_text(errno));
  }
  return {fds[0], fds[1]};
}

}  // namespace aero2::hal
