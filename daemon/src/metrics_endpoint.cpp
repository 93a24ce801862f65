#include "aero2/daemon/metrics_endpoint.hpp"

#include <prometheus/collectable.h>
#include <prometheus/exposer.h>

#include <stdexcept>
#include <utility>

namespace aero2::daemon {

namespace {

// One snapshot per scrape: Collect() is called once per GET /metrics, on an HTTP thread.
class SnapshotCollectable final : public prometheus::Collectable {
 public:
  explicit SnapshotCollectable(std::function<MetricsSample()> sample)
      : sample_(std::move(sample)), build_(build_info()) {}
  std::vector<prometheus::MetricFamily> Collect() const override {
    return metric_families(sample_(), build_);
  }

 private:
  std::function<MetricsSample()> sample_;
  BuildInfo build_;
};

}  // namespace

MetricsEndpoint::MetricsEndpoint(const std::string& host, int port)
    : address_(host + ":" + std::to_string(port)) {  // IPv4 only (daemon_config.cpp: no IPv6 in civetweb)
  try {
    // One HTTP thread: Prometheus scrapes a target one request at a time; a second client waits.
    exposer_ = std::make_unique<prometheus::Exposer>(address_, 1);
  } catch (const std::exception& e) {
    throw std::runtime_error("metrics.listen " + address_ +
                             ": cannot listen (port in use, or not an address " +
                             "of this machine): " + e.what());
  }
}

MetricsEndpoint::~MetricsEndpoint() {
  exposer_.reset();  // joins the HTTP thread before the collectable (and what it calls) goes away
}

void MetricsEndpoint::serve(std::function<MetricsSample()> sample) {
  collectable_ = std::make_shared<SnapshotCollectable>(std::move(sample));
  exposer_->RegisterCollectable(collectable_);
}

}  // namespace aero2::daemon
