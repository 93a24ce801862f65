// Live telemetry over UDP, PlotJuggler-compatible (docs/protocol.md, docs/telemetry.md): one JSON object per
// datagram with a top-level "timestamp" (seconds of the loop clock) and an "aero2" object.
//
// The RT thread offers every tick's record (offer(): decimation, then a wait-free push into a preallocated
// queue); a non-RT thread encodes and sends. A slow or absent receiver never blocks the loop: a full queue or
// a full socket buffer drops the datagram and counts it, and `seq` (consecutive per offered datagram) shows
// the gap to the receiver.
#pragma once

#include <netinet/in.h>
#include <sys/socket.h>

#include <atomic>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "aero2/base/atomic_counters.hpp"
#include "aero2/base/spsc_queue.hpp"
#include "aero2/daemon/worker_thread.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/daemon_config.hpp"

namespace aero2::daemon {

struct TelemetryItem {
  rt::TickRecord record;
  std::uint64_t seq = 0;    // telemetry sequence number: +1 per offered datagram, sent or dropped
  bool amplifiers = false;  // the backend's amplifiers were enabled after this tick
};

// Encodes one datagram into buf (no allocation; real-time safe, though the sender thread is the caller).
// Non-finite optional values are left out, so the text is always valid JSON. Returns the length, or 0 when
// capacity is too small.
std::size_t encode_telemetry(const TelemetryItem& item, std::span<const std::string> controller_names,
                             char* buf, std::size_t capacity) noexcept;

class TelemetrySender {
 public:
  struct Counters {
    std::uint64_t offered = 0;      // datagrams the loop produced (after decimation)
    std::uint64_t queue_drops = 0;  // lost because the queue was full (sender thread too slow)
    std::uint64_t sent = 0;
    std::uint64_t send_drops = 0;   // lost because the socket buffer was full
    std::uint64_t send_errors = 0;  // other sendto() errors (e.g. no route)
  };

  // Resolves the destination and opens the socket; throws std::runtime_error with the cause. Not RT-safe.
  TelemetrySender(const TelemetryParams& params, std::vector<std::string> controller_names);
  ~TelemetrySender();

  void start();  // starts the sender thread
  // RT thread (single producer): applies decimation (final records always pass) and queues. Real-time safe.
  void offer(const rt::TickRecord& record, bool amplifiers) noexcept;
  // Sends everything queued, then stops the thread. Call after the producer has stopped. Not RT-safe.
  void stop();

  Counters counters() const noexcept;
  const std::string& destination() const noexcept { return destination_; }
  // The socket's own address ("127.0.0.1:PORT"): a loopback destination is sent from loopback; otherwise the
  // kernel binds at the first datagram (then "0.0.0.0:0" before it). Not RT-safe.
  std::string source_address() const;
  int decimation() const noexcept { return params_.decimation; }

 private:
  void run() noexcept;
  void send(const TelemetryItem& item) noexcept;

  TelemetryParams params_;
  std::vector<std::string> controller_names_;
  std::string destination_;
  sockaddr_storage address_{};
  socklen_t address_len_ = 0;
  int socket_ = -1;
  int wake_fd_ = -1;  // eventfd: stop() ends the sender's pause
  base::SpscQueue<TelemetryItem> queue_;
  WorkerThread thread_;
  std::atomic<bool> stopping_{false};
  std::uint64_t next_seq_ = 0;  // RT thread
  // offered and queue_drops: the RT thread (producer side); the rest: the sender thread.
  base::AtomicCounters<Counters, &Counters::offered, &Counters::queue_drops, &Counters::sent,
                       &Counters::send_drops, &Counters::send_errors>
      counters_;
};

}  // namespace aero2::daemon
