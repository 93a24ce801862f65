// aero2d's Prometheus endpoint: prometheus-cpp's pull exposer (an embedded civetweb HTTP server) serving
// GET /metrics from one collectable that takes one snapshot per scrape (docs/metrics.md).
//
// kThreads connections are served at once, each for at most kRequestTimeoutMs; the HTTP threads are created
// by the constructor, on the thread that calls it: aero2d constructs this on its
// main thread after keep_off_cpu(), so they inherit the affinity that keeps them off the loop's CPU. They
// never touch the real-time thread: a scrape calls `sample` (PlantService: lifecycle lock, then the same
// snapshot as `status`). Not real-time safe.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "aero2/daemon/metrics_families.hpp"

namespace prometheus {
class Exposer;
class Collectable;
}  // namespace prometheus

namespace aero2::daemon {

class MetricsEndpoint {
 public:
  // Binds host:port and starts answering (an empty body until serve()). Throws std::runtime_error naming the
  // address when it cannot listen (port in use, address not on this machine).
  MetricsEndpoint(const std::string& host, int port);
  ~MetricsEndpoint();  // stops the HTTP threads: within kRequestTimeoutMs (a scrape in progress finishes)
  MetricsEndpoint(const MetricsEndpoint&) = delete;
  MetricsEndpoint& operator=(const MetricsEndpoint&) = delete;

  // From now on each scrape calls `sample` once and exposes metric_families() of it. Call once.
  void serve(std::function<MetricsSample()> sample);

  // The address as given ("127.0.0.1:9871").
  const std::string& address() const { return address_; }

  // The limits under abuse (issue 30; docs/metrics.md "Under abuse", docs/protocol.md "Limits").
  static constexpr int kThreads = 128;            // connections served at once
  static constexpr int kRequestTimeoutMs = 1000;  // per connection: its request read and its reply written
  static constexpr int kQueue = 64;               // accepted, waiting for a thread
  static constexpr int kBacklog = 128;            // the kernel's listen backlog beyond that

 private:
  std::string address_;
  int port_ = 0;
  std::shared_ptr<prometheus::Collectable> collectable_;  // the exposer holds a weak_ptr to it
  std::unique_ptr<prometheus::Exposer> exposer_;
};

}  // namespace aero2::daemon
