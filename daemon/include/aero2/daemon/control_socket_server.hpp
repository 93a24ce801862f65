// The control socket: a Unix-domain stream socket speaking newline-delimited JSON (docs/protocol.md).
//
// One non-RT thread serves every client with poll(): a client that connects and sends nothing, sends half a
// line, or never reads its replies cannot stall the others (per-client buffers are bounded; a client whose
// unread replies exceed the bound, or that stays idle past the timeout, is disconnected). Each request line
// is checked before it is parsed — at most max_request_bytes, JSON nesting depth ≤ 32 — then parsed without
// exceptions; anything malformed gets an error reply and reaches no handler. The handler's reply echoes the
// request's "id" when there is one.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "aero2/daemon/daemon_config.hpp"
#include "aero2/daemon/worker_thread.hpp"

namespace aero2::daemon {

// What the server asks the daemon to do. Called on the server thread, one request at a time.
class ControlRequestHandler {
 public:
  // request is a JSON object. Return {"ok": true, ...} or {"ok": false, "error": "..."}; must not throw.
  virtual nlohmann::json handle(const nlohmann::json& request) noexcept = 0;

 protected:
  ~ControlRequestHandler() = default;
};

// Validates and parses one request line. On failure, returns false and sets error.
bool parse_control_request(std::string_view line, std::size_t max_bytes, nlohmann::json& out,
                           std::string& error);

nlohmann::json error_reply(std::string_view message);

class ControlSocketServer {
 public:
  // Binds and listens (mode and parent folder as configured). Refuses a path where another daemon answers;
  // replaces a stale socket file. Throws std::runtime_error with the cause. Not RT-safe.
  ControlSocketServer(const ControlSocketParams& params, ControlRequestHandler& handler);
  ~ControlSocketServer();  // stops, closes every client and removes the socket file

  void start();
  void stop();

  std::size_t client_count() const noexcept { return clients_now_.load(std::memory_order_relaxed); }
  std::uint64_t requests() const noexcept { return requests_.load(std::memory_order_relaxed); }
  std::uint64_t rejected() const noexcept { return rejected_.load(std::memory_order_relaxed); }
  const std::filesystem::path& path() const noexcept { return params_.path; }

 private:
  struct Client {
    int fd = -1;
    std::string in;
    std::string out;
    bool discarding = false;  // inside an oversized line: drop bytes up to its newline
    bool closing = false;     // close once `out` is written
    std::chrono::steady_clock::time_point last_activity;
  };

  void run() noexcept;
  void accept_clients() noexcept;
  void read_client(Client& c);  // may throw std::bad_alloc: run() closes that client
  void write_client(Client& c) noexcept;
  void handle_line(Client& c, std::string_view line);
  void queue_reply(Client& c, const nlohmann::json& reply) noexcept;

  ControlSocketParams params_;
  ControlRequestHandler& handler_;
  int listen_fd_ = -1;
  int wake_fd_ = -1;
  std::vector<Client> clients_;
  WorkerThread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<std::size_t> clients_now_{0};
  std::atomic<std::uint64_t> requests_{0};
  std::atomic<std::uint64_t> rejected_{0};
};

}  // namespace aero2::daemon
