#include "aero2/daemon/control_socket_server.hpp"

#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "aero2/base/json_depth.hpp"

namespace aero2::daemon {

namespace {

constexpr std::size_t kMaxUnsentBytes = 1 << 20;  // replies a client has not read: beyond this it is dropped
// Unread replies beyond which the server stops taking that client's requests until it reads (back-pressure).
constexpr std::size_t kMaxUnreadBeforePause = 64 * 1024;
constexpr int kMaxDepth = 32;
// A reserved seat's holder must send its one request within this time of connecting (aero2ctl sends it at
// once), and read its reply within as long.
constexpr auto kSeatTimeout = std::chrono::seconds(1);

bool allowed_on_seat(const nlohmann::json& request) {
  const auto cmd = request.find("cmd");
  return cmd != request.end() && cmd->is_string() && (*cmd == "stop" || *cmd == "disarm" || *cmd == "status");
}

sockaddr_un socket_address(const std::filesystem::path& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string p = path.string();
  if (p.size() >= sizeof addr.sun_path) throw std::runtime_error("control socket: path too long: " + p);
  std::memcpy(addr.sun_path, p.c_str(), p.size() + 1);
  return addr;
}

}  // namespace

nlohmann::json error_reply(std::string_view message) {
  return {{"ok", false}, {"error", std::string(message)}};
}

bool parse_control_request(std::string_view line, std::size_t max_bytes, nlohmann::json& out,
                           std::string& error) {
  // The documented limit counts the newline that ends the line (the caller passes the line without it).
  if (line.size() + 1 > max_bytes) {
    error = "request exceeds " + std::to_string(max_bytes) + " bytes (newline included)";
    return false;
  }
  // A NUL byte would end the parse early in some readers and hide the rest of the line: refuse it.
  if (const auto nul = line.find('\0'); nul != std::string_view::npos) {
    error = "request contains a NUL byte at offset " + std::to_string(nul);
    return false;
  }
  if (base::json_nesting_depth(line, kMaxDepth) > kMaxDepth) {
    error = "request nests deeper than " + std::to_string(kMaxDepth) + " levels";
    return false;
  }
  // Duplicate keys: nlohmann keeps the last one, so {"cmd":"disarm","cmd":"arm"} would arm. The parser
  // callback sees every key before it is stored; one set of keys per open object (depth ≤ 32, checked).
  std::vector<std::vector<std::string>> open_objects;
  std::string duplicate;
  const nlohmann::json::parser_callback_t check_keys = [&](int /*depth*/, nlohmann::json::parse_event_t event,
                                                           nlohmann::json& parsed) {
    using Event = nlohmann::json::parse_event_t;
    if (event == Event::object_start) {
      open_objects.emplace_back();
    } else if (event == Event::object_end) {
      if (!open_objects.empty()) open_objects.pop_back();
    } else if (event == Event::key && !open_objects.empty()) {
      auto& keys = open_objects.back();
      const auto& key = parsed.get_ref<const std::string&>();
      if (std::find(keys.begin(), keys.end(), key) != keys.end()) {
        if (duplicate.empty()) duplicate = key;
      } else {
        keys.push_back(key);
      }
    }
    return true;
  };
  out = nlohmann::json::parse(line, check_keys, /*allow_exceptions=*/false);
  if (out.is_discarded()) {
    error = "malformed JSON";
    return false;
  }
  if (!duplicate.empty()) {
    error = "duplicate key '" + duplicate + "'";
    return false;
  }
  if (!out.is_object()) {
    error = "a request is a JSON object";
    return false;
  }
  return true;
}

ControlSocketServer::ControlSocketServer(const ControlSocketParams& params, ControlRequestHandler& handler)
    : params_(params), handler_(handler) {
  const sockaddr_un addr = socket_address(params_.path);
  const auto parent = params_.path.parent_path();
  std::error_code ec;
  if (!parent.empty() && !std::filesystem::create_directories(parent, ec) && ec) {
    throw std::runtime_error("control socket: cannot create folder " + parent.string() + ": " + ec.message());
  }
  // A socket file that exists: either another daemon serves it (refuse) or it is stale (replace it).
  struct stat st {};
  if (::lstat(addr.sun_path, &st) == 0) {
    if (!S_ISSOCK(st.st_mode)) {
      throw std::runtime_error("control socket: " + params_.path.string() + " exists and is not a socket");
    }
    const int probe = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    const bool alive =
        probe >= 0 && ::connect(probe, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0;
    if (probe >= 0) ::close(probe);
    if (alive)
      throw std::runtime_error("control socket: another process is serving " + params_.path.string());
    ::unlink(addr.sun_path);
  }
  listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (listen_fd_ < 0)
    throw std::runtime_error(std::string("control socket: socket(): ") + std::strerror(errno));
  // The socket is created with the requested mode (umask), then chmod'ed in case umask was wider.
  const mode_t old_mask = ::umask(static_cast<mode_t>(~params_.mode & 0777));
  const int rc = ::bind(listen_fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr);
  const int bind_errno = errno;
  ::umask(old_mask);
  if (rc != 0) {
    ::close(listen_fd_);
    std::string hint;
    if (bind_errno == EACCES || bind_errno == EPERM) {
      // Issue 25 item 7: the unit's command run by hand as its user, /run/aero2 still root's.
      hint = " (user " + std::to_string(::geteuid()) + " may not create files in " + parent.string() +
             "; under systemd RuntimeDirectory=aero2 makes it the service user's; by hand: install -d -o "
             "aero2 -g aero2 " +
             parent.string() + ", or give another control_socket.path / --control-socket)";
    }
    throw std::runtime_error("control socket: cannot bind " + params_.path.string() + ": " +
                             std::strerror(bind_errno) + hint);
  }
  if (::chmod(addr.sun_path, params_.mode) != 0 || ::listen(listen_fd_, 64) != 0) {
    const int err = errno;
    ::close(listen_fd_);
    ::unlink(addr.sun_path);
    throw std::runtime_error("control socket: " + params_.path.string() + ": " + std::strerror(err));
  }
  wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (wake_fd_ < 0) throw std::runtime_error(std::string("control socket: eventfd: ") + std::strerror(errno));
  clients_.reserve(static_cast<std::size_t>(params_.max_clients) + kReservedSeats);
}

ControlSocketServer::~ControlSocketServer() {
  stop();
  for (auto& c : clients_) ::close(c.fd);
  if (listen_fd_ >= 0) {
    ::close(listen_fd_);
    ::unlink(params_.path.c_str());
  }
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

void ControlSocketServer::start() {
  thread_.start("aero2-control", [this] { run(); });
}

void ControlSocketServer::stop() {
  if (!thread_.running()) return;
  stopping_.store(true, std::memory_order_release);
  const std::uint64_t one = 1;
  (void)!::write(wake_fd_, &one, sizeof one);
  thread_.boost();
  thread_.join();
}

void ControlSocketServer::accept_clients() noexcept {
  for (;;) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) return;  // EAGAIN, or a transient error: poll again
    const auto seats = static_cast<std::size_t>(
        std::count_if(clients_.begin(), clients_.end(), [](const Client& c) { return c.seat; }));
    const bool full = clients_.size() - seats >= static_cast<std::size_t>(params_.max_clients);
    bool seat = false;
    if (full && !evict_for_newcomer()) {
      seat = true;
      // Every connection has a request in progress and reads its replies: the newcomer gets a reserved seat,
      // where it may send one request, `stop`, `disarm` or `status`.
      if (seats >= kReservedSeats && !free_oldest_seat()) {
        const std::string reply = error_reply("too many clients").dump() + "\n";
        (void)!::send(fd, reply.data(), reply.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
        ::close(fd);
        rejected_.fetch_add(1, std::memory_order_relaxed);
        continue;
      }
    }
    Client c;
    c.fd = fd;
    c.seat = seat;
    c.connected = c.last_activity = Clock::now();
    clients_.push_back(std::move(c));
    // Read what the client has sent already (aero2ctl sends its request right after connecting): a request
    // that has arrived protects a reserved seat from the next newcomer (free_oldest_seat).
    try {
      read_client(clients_.back());
    } catch (...) {
      clients_.back().closing = true;
    }
  }
}

void ControlSocketServer::evict(Client& victim, std::string_view why) noexcept {
  victim.out.clear();
  queue_reply(victim, error_reply(why));
  write_client(victim);
  // Removed now (not at the end of the round) so that the new client has its slot.
  ::close(victim.fd);
  clients_.erase(clients_.begin() + (&victim - clients_.data()));
  evicted_.fetch_add(1, std::memory_order_relaxed);
}

bool ControlSocketServer::evict_for_newcomer() noexcept {
  // First a connection that does not read its replies: it has replies the kernel would not take (its socket
  // buffer is full), the most unread first. It can lose nothing it would read. Then the longest-idle one with
  // nothing in progress (no buffered request, no pending reply). Connections that hold a slot and read
  // nothing, or do nothing, therefore cannot lock an operator out.
  Client* unread = nullptr;
  Client* idle = nullptr;
  for (auto& c : clients_) {
    if (c.seat) continue;
    if (!c.out.empty()) {  // also a half-closed client that sent its requests and never reads the replies
      if (unread == nullptr || c.out.size() > unread->out.size()) unread = &c;
    } else if (!c.closing && !c.pending && c.in.find('\n') == std::string::npos) {
      if (idle == nullptr || c.last_activity < idle->last_activity) idle = &c;
    }
  }
  if (unread != nullptr) {
    evict(*unread, "too many clients: closing a connection that does not read its replies");
    return true;
  }
  if (idle != nullptr) {
    evict(*idle, "too many clients: closing the longest-idle connection");
    return true;
  }
  return false;
}

bool ControlSocketServer::free_oldest_seat() noexcept {
  // A seat whose holder has not sent its whole request yet goes to the newcomer (the oldest first), so that
  // connections that take the seats and send nothing cannot keep the operator out either.
  Client* oldest = nullptr;
  for (auto& c : clients_) {
    if (!c.seat || c.closing || c.in.find('\n') != std::string::npos) continue;
    if (oldest == nullptr || c.connected < oldest->connected) oldest = &c;
  }
  if (oldest == nullptr) return false;
  evict(*oldest, "too many clients: the reserved seat went to a newer connection");
  return true;
}

void ControlSocketServer::queue_reply(Client& c, const nlohmann::json& reply) noexcept {
  try {
    c.out += reply.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    c.out += '\n';
  } catch (...) {
    c.closing = true;
  }
  if (c.out.size() > kMaxUnsentBytes) {
    // The client sends requests but does not read the replies: drop it rather than buffer without bound.
    c.out.clear();
    c.closing = true;
    ::shutdown(c.fd, SHUT_RDWR);
  }
}

void ControlSocketServer::handle_line(Client& c, std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.find_first_not_of(" \t") == std::string_view::npos) return;  // blank lines are keep-alives
  requests_.fetch_add(1, std::memory_order_relaxed);
  if (c.seat) {
    // One request per reserved seat: answered, then closed; whatever it sent after it is dropped.
    c.closing = true;
    c.in.clear();
    c.discarding = false;
  }
  nlohmann::json request;
  std::string error;
  // The newline is not in `line`: the limit passed on counts it.
  if (!parse_control_request(line, static_cast<std::size_t>(params_.max_request_bytes), request, error)) {
    rejected_.fetch_add(1, std::memory_order_relaxed);
    queue_reply(c, error_reply(error));
    return;
  }
  if (c.seat && !allowed_on_seat(request)) {
    rejected_.fetch_add(1, std::memory_order_relaxed);
    nlohmann::json refused = error_reply(
        "too many clients: every connection is busy; a new connection may only send stop, disarm or status "
        "until one frees");
    if (const auto id = request.find("id"); id != request.end()) refused["id"] = *id;
    queue_reply(c, refused);
    return;
  }
  AppliedCheck applied;
  nlohmann::json reply = handler_.handle(request, applied);
  if (!reply.is_object()) reply = error_reply("internal error: handler reply is not an object");
  if (reply.value("ok", false) == false) rejected_.fetch_add(1, std::memory_order_relaxed);
  const auto id = request.find("id");
  if (id != request.end()) reply["id"] = *id;
  if (applied && reply.value("ok", false)) {
    c.pending = std::move(applied);
    c.pending_reply = std::move(reply);
    c.pending_since = Clock::now();
    return;
  }
  queue_reply(c, reply);
}

void ControlSocketServer::finish_pending(Client& c, bool applied, const std::string& refusal) noexcept {
  c.pending = nullptr;
  try {
    if (refusal.empty()) {
      c.pending_reply["applied"] = applied;
    } else {
      // The loop refused it (the select guard): the reply is that error, with the request's id.
      nlohmann::json error = error_reply(refusal);
      const auto id = c.pending_reply.find("id");
      if (id != c.pending_reply.end()) error["id"] = *id;
      c.pending_reply = std::move(error);
      rejected_.fetch_add(1, std::memory_order_relaxed);
    }
  } catch (...) {
  }
  queue_reply(c, c.pending_reply);
  c.pending_reply = nullptr;
}

void ControlSocketServer::read_client(Client& c) {
  // Read only while the client's unhandled input and unread replies are small: beyond that the bytes stay
  // in the kernel's socket buffer and the client's own writes block (its problem, nobody else's).
  const std::size_t max_buffered = static_cast<std::size_t>(params_.max_request_bytes) + 16384;
  char buf[16384];
  while (c.in.size() < max_buffered && c.out.size() < kMaxUnreadBeforePause) {
    const ssize_t n = ::recv(c.fd, buf, sizeof buf, MSG_DONTWAIT);
    if (n == 0) {
      c.closing = true;  // the client closed its end; requests already received are still answered
      return;
    }
    if (n < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return;
      c.out.clear();
      c.in.clear();
      c.closing = true;
      return;
    }
    c.last_activity = Clock::now();
    c.sent_any = true;
    c.in.append(buf, static_cast<std::size_t>(n));
  }
}

bool ControlSocketServer::next_line(Client& c, std::string& line) {
  const auto limit = static_cast<std::size_t>(params_.max_request_bytes);
  for (;;) {
    const auto nl = c.in.find('\n');
    if (c.discarding) {
      if (nl == std::string::npos) {
        c.in.clear();
        return false;
      }
      c.discarding = false;
      c.in.erase(0, nl + 1);
      continue;
    }
    if (nl == std::string::npos) {
      if (c.in.size() >= limit) {  // its newline, still to come, would be byte limit + 1
        rejected_.fetch_add(1, std::memory_order_relaxed);
        requests_.fetch_add(1, std::memory_order_relaxed);
        queue_reply(c, error_reply("request exceeds " + std::to_string(limit) + " bytes (newline included)"));
        c.in.clear();
        c.discarding = true;
      }
      return false;
    }
    line.assign(c.in, 0, nl);
    c.in.erase(0, nl + 1);
    return true;  // an oversized complete line is refused by parse_control_request
  }
}

void ControlSocketServer::write_client(Client& c) noexcept {
  while (!c.out.empty()) {
    const ssize_t n = ::send(c.fd, c.out.data(), c.out.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    if (n > 0) {
      c.out.erase(0, static_cast<std::size_t>(n));
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return;
    c.out.clear();  // EPIPE, ECONNRESET: the client is gone
    c.closing = true;
    return;
  }
}

namespace {

// `stop` and `disarm` go first in a round: they only ever make the plant safer. A cheap textual test on the
// raw line (the request is parsed and checked in full when it is handled).
bool is_priority_request(std::string_view line) {
  return line.find("\"stop\"") != std::string_view::npos || line.find("\"disarm\"") != std::string_view::npos;
}

}  // namespace

void ControlSocketServer::run() noexcept {
  std::vector<pollfd> fds;
  fds.reserve(static_cast<std::size_t>(params_.max_clients) + kReservedSeats + 2);
  std::vector<std::string> lines;  // this round's request per client ("" : none)
  const auto idle_limit = std::chrono::duration<double>(params_.idle_timeout_s);
  const auto first_byte_limit = std::chrono::duration<double>(params_.first_request_timeout_s);
  constexpr auto kPendingLimit = std::chrono::milliseconds(100);
  while (!stopping_.load(std::memory_order_acquire)) {
    fds.clear();
    fds.push_back({listen_fd_, POLLIN, 0});
    fds.push_back({wake_fd_, POLLIN, 0});
    bool buffered = false;  // a whole request waits in some client's buffer: do not sleep
    bool pending = false;   // a reply waits for the loop: look again within a millisecond
    for (const auto& c : clients_) {
      const bool can_read = !c.closing &&
                            c.in.size() < static_cast<std::size_t>(params_.max_request_bytes) + 16384 &&
                            c.out.size() < kMaxUnreadBeforePause;
      short events = can_read ? POLLIN : 0;
      if (!c.out.empty()) events = static_cast<short>(events | POLLOUT);
      fds.push_back({c.fd, events, 0});
      if (c.pending) pending = true;
      if (!c.pending && c.in.find('\n') != std::string::npos) buffered = true;
    }
    const int timeout_ms = buffered ? 0 : pending ? 1 : 250;
    const int rc = ::poll(fds.data(), fds.size(), timeout_ms);
    if (rc < 0 && errno != EINTR) break;
    if (stopping_.load(std::memory_order_acquire)) break;
    for (std::size_t i = 0; i < clients_.size(); ++i) {
      Client& c = clients_[i];
      const short rev = fds[i + 2].revents;
      try {
        if ((rev & POLLIN) != 0 && !c.closing) read_client(c);
      } catch (...) {
        // Out of memory while buffering this client: drop it, keep serving the others.
        c.out.clear();
        c.in.clear();
        c.closing = true;
      }
      if ((rev & (POLLERR | POLLNVAL)) != 0 || ((rev & POLLHUP) != 0 && (rev & POLLIN) == 0)) {
        c.out.clear();  // both directions are gone
        c.in.clear();
        c.pending = nullptr;
        c.closing = true;
      }
    }
    // Replies that waited for the loop.
    const auto now = Clock::now();
    for (auto& c : clients_) {
      if (!c.pending) continue;
      bool applied = false;
      std::string refusal;
      try {
        applied = c.pending(refusal);
      } catch (...) {
      }
      if (applied || now - c.pending_since > kPendingLimit)
        finish_pending(c, applied && refusal.empty(), refusal);
    }
    // This round's requests: at most one per client, stop/disarm first.
    lines.assign(clients_.size(), std::string());
    for (std::size_t i = 0; i < clients_.size(); ++i) {
      Client& c = clients_[i];
      if (c.pending || c.out.size() >= kMaxUnreadBeforePause || (c.seat && c.closing)) continue;
      try {
        while (lines[i].empty() && next_line(c, lines[i])) {
          std::string_view l = lines[i];
          if (l.find_first_not_of(" \t\r") == std::string_view::npos) lines[i].clear();  // keep-alive
        }
      } catch (...) {
        c.closing = true;
      }
    }
    for (const bool priority : {true, false}) {
      for (std::size_t i = 0; i < clients_.size(); ++i) {
        if (lines[i].empty() || is_priority_request(lines[i]) != priority) continue;
        try {
          handle_line(clients_[i], lines[i]);
        } catch (...) {
          clients_[i].out.clear();
          clients_[i].closing = true;
        }
        lines[i].clear();
      }
    }
    for (auto& c : clients_) {
      if (!c.out.empty()) write_client(c);
      const auto t = Clock::now();
      const bool silent = !c.sent_any && t - c.connected > first_byte_limit;
      const bool seat_expired = c.seat && t - c.connected > kSeatTimeout;
      if (!c.closing && !c.pending && (silent || seat_expired || t - c.last_activity > idle_limit)) {
        queue_reply(c, error_reply(seat_expired ? "idle timeout: no request within 1 s on a reserved seat"
                                   : silent     ? "idle timeout: no request since connecting: closing"
                                                : "idle timeout: closing"));
        write_client(c);
        c.out.clear();  // also drops replies a client never reads
        c.closing = true;
      } else if (c.closing && !c.out.empty() && (seat_expired || t - c.last_activity > idle_limit)) {
        c.out.clear();  // a half-closed client that never reads what is left
      }
    }
    // Remove clients that are done: closed by either side, nothing left to answer or write.
    clients_.erase(std::remove_if(clients_.begin(), clients_.end(),
                                  [](const Client& c) {
                                    const bool unanswered = c.pending || c.in.find('\n') != std::string::npos;
                                    if (c.closing && c.out.empty() && !unanswered) {
                                      ::close(c.fd);
                                      return true;
                                    }
                                    return false;
                                  }),
                   clients_.end());
    if ((fds[0].revents & POLLIN) != 0) accept_clients();
    clients_now_.store(clients_.size(), std::memory_order_relaxed);
  }
}

}  // namespace aero2::daemon
