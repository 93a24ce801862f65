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

#include "aero2/config/json_depth.hpp"

namespace aero2::daemon {

namespace {

constexpr std::size_t kMaxUnsentBytes = 1 << 20;  // replies a client has not read: beyond this it is dropped
constexpr int kMaxDepth = 32;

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
  if (line.size() > max_bytes) {
    error = "request exceeds " + std::to_string(max_bytes) + " bytes";
    return false;
  }
  if (config::json_nesting_depth(line, kMaxDepth) > kMaxDepth) {
    error = "request nests deeper than " + std::to_string(kMaxDepth) + " levels";
    return false;
  }
  out = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
  if (out.is_discarded()) {
    error = "malformed JSON";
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
    throw std::runtime_error("control socket: cannot bind " + params_.path.string() + ": " +
                             std::strerror(bind_errno));
  }
  if (::chmod(addr.sun_path, params_.mode) != 0 || ::listen(listen_fd_, 64) != 0) {
    const int err = errno;
    ::close(listen_fd_);
    ::unlink(addr.sun_path);
    throw std::runtime_error("control socket: " + params_.path.string() + ": " + std::strerror(err));
  }
  wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (wake_fd_ < 0) throw std::runtime_error(std::string("control socket: eventfd: ") + std::strerror(errno));
  clients_.reserve(static_cast<std::size_t>(params_.max_clients));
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
    if (clients_.size() >= static_cast<std::size_t>(params_.max_clients)) {
      const std::string reply = error_reply("too many clients").dump() + "\n";
      (void)!::send(fd, reply.data(), reply.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
      ::close(fd);
      rejected_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    Client c;
    c.fd = fd;
    c.last_activity = std::chrono::steady_clock::now();
    clients_.push_back(std::move(c));
  }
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
  nlohmann::json request;
  std::string error;
  if (!parse_control_request(line, static_cast<std::size_t>(params_.max_request_bytes), request, error)) {
    rejected_.fetch_add(1, std::memory_order_relaxed);
    queue_reply(c, error_reply(error));
    return;
  }
  nlohmann::json reply = handler_.handle(request);
  if (!reply.is_object()) reply = error_reply("internal error: handler reply is not an object");
  if (reply.value("ok", false) == false) rejected_.fetch_add(1, std::memory_order_relaxed);
  const auto id = request.find("id");
  if (id != request.end()) reply["id"] = *id;
  queue_reply(c, reply);
}

void ControlSocketServer::read_client(Client& c) {
  char buf[16384];
  const auto limit = static_cast<std::size_t>(params_.max_request_bytes);
  for (;;) {
    const ssize_t n = ::recv(c.fd, buf, sizeof buf, MSG_DONTWAIT);
    if (n == 0) {
      c.closing = true;  // the client closed its end; replies still queued are flushed if it reads them
      c.in.clear();
      return;
    }
    if (n < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return;
      c.out.clear();
      c.closing = true;
      return;
    }
    c.last_activity = std::chrono::steady_clock::now();
    std::string_view chunk(buf, static_cast<std::size_t>(n));
    while (!chunk.empty()) {
      const auto nl = chunk.find('\n');
      if (c.discarding) {
        if (nl == std::string_view::npos) break;
        c.discarding = false;
        chunk.remove_prefix(nl + 1);
        continue;
      }
      if (nl == std::string_view::npos) {
        c.in.append(chunk);
        if (c.in.size() > limit) {
          rejected_.fetch_add(1, std::memory_order_relaxed);
          requests_.fetch_add(1, std::memory_order_relaxed);
          queue_reply(c, error_reply("request exceeds " + std::to_string(limit) + " bytes"));
          c.in.clear();
          c.discarding = true;
        }
        break;
      }
      if (c.in.size() + nl > limit) {
        rejected_.fetch_add(1, std::memory_order_relaxed);
        requests_.fetch_add(1, std::memory_order_relaxed);
        queue_reply(c, error_reply("request exceeds " + std::to_string(limit) + " bytes"));
        c.in.clear();
      } else if (c.in.empty()) {
        handle_line(c, chunk.substr(0, nl));
      } else {
        c.in.append(chunk.substr(0, nl));
        const std::string line = std::move(c.in);
        c.in.clear();
        handle_line(c, line);
      }
      chunk.remove_prefix(nl + 1);
      if (c.closing) return;
    }
  }
}

void ControlSocketServer::write_client(Client& c) noexcept {
  while (!c.out.empty()) {
    const ssize_t n = ::send(c.fd, c.out.data(), c.out.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    if (n > 0) {
      c.out.erase(0, static_cast<std::size_t>(n));
      c.last_activity = std::chrono::steady_clock::now();
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return;
    c.out.clear();  // EPIPE, ECONNRESET: the client is gone
    c.closing = true;
    return;
  }
}

void ControlSocketServer::run() noexcept {
  std::vector<pollfd> fds;
  fds.reserve(static_cast<std::size_t>(params_.max_clients) + 2);
  const auto idle_limit = std::chrono::duration<double>(params_.idle_timeout_s);
  while (!stopping_.load(std::memory_order_acquire)) {
    fds.clear();
    fds.push_back({listen_fd_, POLLIN, 0});
    fds.push_back({wake_fd_, POLLIN, 0});
    for (const auto& c : clients_) {
      short events = c.closing ? 0 : POLLIN;
      if (!c.out.empty()) events = static_cast<short>(events | POLLOUT);
      fds.push_back({c.fd, events, 0});
    }
    const int rc = ::poll(fds.data(), fds.size(), 250);
    if (rc < 0 && errno != EINTR) break;
    if (stopping_.load(std::memory_order_acquire)) break;
    for (std::size_t i = 0; i < clients_.size(); ++i) {
      Client& c = clients_[i];
      const short rev = fds[i + 2].revents;
      try {
        if ((rev & POLLIN) != 0 && !c.closing) read_client(c);
      } catch (...) {
        // Out of memory while buffering or answering this client: drop it, keep serving the others.
        c.out.clear();
        c.closing = true;
      }
      if ((rev & (POLLERR | POLLNVAL)) != 0) {
        c.out.clear();
        c.closing = true;
      }
      if (!c.out.empty()) write_client(c);
      if ((rev & POLLHUP) != 0 && (rev & POLLIN) == 0) {
        c.out.clear();  // both directions are gone
        c.closing = true;
      }
      const auto now = std::chrono::steady_clock::now();
      if (now - c.last_activity > idle_limit) {
        if (!c.closing) {
          queue_reply(c, error_reply("idle timeout: closing"));
          write_client(c);
        }
        c.out.clear();  // also drops replies a half-closed client never reads
        c.closing = true;
      }
    }
    // Remove clients that are done: closed by either side and nothing left to write.
    clients_.erase(std::remove_if(clients_.begin(), clients_.end(),
                                  [](const Client& c) {
                                    if (c.closing && c.out.empty()) {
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
