#include "aero2/daemon/metrics_endpoint.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <prometheus/collectable.h>
#include <prometheus/exposer.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include "aero2/daemon/worker_thread.hpp"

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
    : address_(host + ":" + std::to_string(port)), port_(port) {
  // civetweb (libcivetweb 1.15) serves each connection on one of num_threads threads from the first byte
  // to the last; the others wait in its queue (connection_queue), then in the kernel's listen backlog. One
  // thread let a single silent connection hold every scrape for civetweb's default 30-s request timeout
  // (issue 30). Now: kThreads connections at once, each cut kRequestTimeoutMs after a thread took it
  // (reading the request and writing the reply: a slowloris ends there too), no keep-alive (a connection
  // is one request), and at most kThreads + kQueue + kBacklog connections held; the kernel refuses the
  // rest until a thread frees. So N idle connections delay a scrape by ⌊N / kThreads⌋ request timeouts at
  // most (docs/metrics.md, "Under abuse"). Debian builds civetweb with 100-KiB thread stacks: 128 threads
  // lock 12.5 MiB under aero2d's mlockall.
  const std::vector<std::string> options{"listening_ports",    address_,  // IPv4 only: daemon_config.cpp
                                         "num_threads",        std::to_string(kThreads),
                                         "request_timeout_ms", std::to_string(kRequestTimeoutMs),
                                         "enable_keep_alive",  "no",
                                         "connection_queue",   std::to_string(kQueue),
                                         "listen_backlog",     std::to_string(kBacklog)};
  try {
    exposer_ = std::make_unique<prometheus::Exposer>(options);
  } catch (const std::exception& e) {
    throw std::runtime_error("metrics.listen " + address_ +
                             ": cannot listen (port in use, or not an address " +
                             "of this machine): " + e.what());
  }
}

MetricsEndpoint::~MetricsEndpoint() {
  // civetweb's accepting thread notices the stop only when its poll() returns, which it does every 2 s
  // without a connection: a loopback connection every 20 ms wakes it, so that the endpoint closes within one
  // request timeout (the threads serving a connection end at the latest then) instead of 2 s more.
  std::atomic<bool> stopped{false};
  WorkerThread waker;
  try {
    waker.start(
        "aero2-metrics-w",
        [this, &stopped] {
          const std::string host = address_.substr(0, address_.rfind(':'));
          sockaddr_in a{};
          a.sin_family = AF_INET;
          a.sin_port = htons(static_cast<std::uint16_t>(port_));
          if (host == "0.0.0.0" || ::inet_pton(AF_INET, host.c_str(), &a.sin_addr) != 1)
            a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
          while (!stopped.load()) {
            const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
            if (fd >= 0) {
              (void)::connect(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a);  // in progress is enough
              ::close(fd);
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
          }
        },
        std::size_t{64} * 1024);
  } catch (const std::exception&) {
    // No thread: the endpoint closes within civetweb's 2 s instead.
  }
  exposer_.reset();  // joins the HTTP threads before the collectable (and what it calls) goes away
  stopped.store(true);
  waker.join();
}

void MetricsEndpoint::serve(std::function<MetricsSample()> sample) {
  collectable_ = std::make_shared<SnapshotCollectable>(std::move(sample));
  exposer_->RegisterCollectable(collectable_);
}

}  // namespace aero2::daemon
