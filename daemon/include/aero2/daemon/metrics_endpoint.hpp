// aero2d's Prometheus endpoint: prometheus-cpp's pull exposer (an embedded civetweb HTTP server) serving
// GET /metrics from one collectable that takes one snapshot per scrape (docs/metrics.md).
//
// The HTTP threads are created by the constructor, on the thread that calls it: aero2d constructs this on its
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
  ~MetricsEndpoint();  // stops the HTTP threads (a scrape in progress finishes first)
  MetricsEndpoint(const MetricsEndpoint&) = delete;
  MetricsEndpoint& operator=(const MetricsEndpoint&) = delete;

  // From now on each scrape calls `sample` once and exposes metric_families() of it. Call once.
  void serve(std::function<MetricsSample()> sample);

  // The address as given ("127.0.0.1:9871").
  const std::string& address() const { return address_; }

 private:
  std::string address_;
  std::shared_ptr<prometheus::Collectable> collectable_;  // the exposer holds a weak_ptr to it
  std::unique_ptr<prometheus::Exposer> exposer_;
};

}  // namespace aero2::daemon
