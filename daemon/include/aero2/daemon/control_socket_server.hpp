// The control socket: a Unix-domain stream socket speaking newline-delimited JSON (docs/protocol.md).
//
// One non-RT thread serves every client with poll(), in rounds (docs/protocol.md states the guarantees):
//   - each round handles at most one request per client, and `stop`/`disarm` before any other request of
//     that round: a client pipelining thousands of requests delays another by one request, not by its queue;
//   - nothing blocks the thread: a request that takes effect at the next tick (set_reference, select,
//     run_profile) leaves its client waiting for the loop's record, and the reply goes out when the loop has
//     applied it (or says "applied": false after 100 ms) — requests behind it on that connection wait, in
//     order; replies are queued and written without blocking, and a client's input is read only while its
//     unsent replies stay below a bound (the rest stays in the kernel buffer: back-pressure on that client);
//   - a connection that sends no byte within first_request_timeout_s, or nothing for idle_timeout_s, is
//     closed; with the table full, a new connection evicts a client that does not read its replies (the
//     most unread first), else the longest-idle client that has no request in progress; when every client
//     is busy and reading, it gets one of kReservedSeats reserved seats, where it may send one request,
//     `stop`, `disarm` or `status` (an operator can always stop the plant; docs/protocol.md argues why).
// Each request line is checked before it is parsed — at most max_request_bytes with its newline, no NUL
// byte, JSON nesting depth ≤ 32, no duplicate key — then parsed without exceptions; anything malformed gets
// an error reply and reaches no handler. The handler's reply echoes the request's "id" when there is one.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "aero2/daemon/worker_thread.hpp"
#include "aero2/system/daemon_config.hpp"

namespace aero2::daemon {

// A reply that takes effect at the loop's next tick: true once the loop has settled it, applied or refused
// (then `refusal` says why and the reply becomes that error). Called on the server thread (it reads the
// loop's published record), at most every millisecond, for at most 100 ms.
using AppliedCheck = std::function<bool(std::string& refusal)>;

// What the server asks the daemon to do. Called on the server thread, one request at a time.
class ControlRequestHandler {
 public:
  // request is a JSON object. Return {"ok": true, ...} or {"ok": false, "error": "..."}; must not throw.
  // Setting `applied` defers the reply: the server sends it with "applied": true once applied() is, the
  // refusal as an error when the loop refused it, or "applied": false after 100 ms, without blocking in
  // between.
  virtual nlohmann::json handle(const nlohmann::json& request, AppliedCheck& applied) noexcept = 0;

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
  std::uint64_t evicted() const noexcept { return evicted_.load(std::memory_order_relaxed); }
  // Seats beyond control_socket.max_clients for a newcomer that finds every client busy.
  static constexpr std::size_t kReservedSeats = 4;
  const std::filesystem::path& path() const noexcept { return params_.path; }

 private:
  using Clock = std::chrono::steady_clock;
  struct Client {
    int fd = -1;
    std::string in;           // bytes received and not yet handled (bounded: see read_client)
    std::string out;          // replies not yet written
    bool discarding = false;  // inside an oversized line: drop bytes up to its newline
    bool closing = false;     // close once `out` is written
    bool sent_any = false;    // has sent at least one byte
    bool seat = false;        // on a reserved seat: one request (stop, disarm, status), then closed
    Clock::time_point connected;
    Clock::time_point last_activity;
    // A reply waiting for the loop to apply its request (the connection's next requests wait behind it).
    AppliedCheck pending;
    nlohmann::json pending_reply;
    Clock::time_point pending_since;
  };

  void run() noexcept;
  void accept_clients() noexcept;
  // With the table full: closes a client that does not read its replies, else the longest-idle one; false
  // when every client is busy (has a request in progress) and reads.
  bool evict_for_newcomer() noexcept;
  // With every reserved seat taken: closes the oldest seat holder that has not sent its request yet.
  bool free_oldest_seat() noexcept;
  void evict(Client& victim, std::string_view why) noexcept;  // told why, closed and removed now
  void read_client(Client& c);  // may throw std::bad_alloc: run() closes that client
  // The next whole line of c.in (without its newline), or nullopt; refuses oversized lines on the way.
  bool next_line(Client& c, std::string& line);
  void write_client(Client& c) noexcept;
  void handle_line(Client& c, std::string_view line);
  void finish_pending(Client& c, bool applied, const std::string& refusal) noexcept;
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
  std::atomic<std::uint64_t> evicted_{0};
};

}  // namespace aero2::daemon
