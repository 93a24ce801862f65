// aero2d's Prometheus metrics (docs/metrics.md) as a pure function of one snapshot: the same StatusSnapshot
// the control socket's `status` reply is formatted from (status_report.hpp), plus the wake-up latency
// histogram's counts re-binned into Prometheus buckets and the faults counted by cause. One scrape = one
// snapshot, so the values of a scrape belong together (the tests compare them with `status`).
//
// Nothing here runs on, or adds work to, the real-time thread: the latency buckets are read from the
// histogram the loop already keeps (rt::TimingHistogram, relaxed atomic loads on the reader's side), and
// rt/ is not changed. Not real-time safe (allocates); runs on the metrics endpoint's HTTP thread.
#pragma once

#include <prometheus/metric_family.h>

#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "aero2/daemon/status_report.hpp"
#include "aero2/rt/realtime_stats.hpp"

namespace aero2::daemon {

// Upper bounds (µs) of aero2_loop_wakeup_latency_seconds' buckets for a 2-ms loop; +Inf follows.
inline constexpr std::array<double, 9> kWakeupBucketsUs{5, 10, 20, 50, 100, 200, 500, 1000, 2000};

struct LatencyBuckets {
  std::vector<double> upper_bounds_s;     // finite bounds, ascending
  std::vector<std::uint64_t> cumulative;  // samples below each bound (same size)
  std::uint64_t count = 0;                // every sample, including those beyond the histogram's range
  double sum_s = 0.0;                     // the loop's running sum of the latencies
};

// Re-bins the loop's 1-µs histogram: bucket i holds [i, i+1) µs, so `cumulative[k]` counts the samples
// below bound k (Prometheus' le is ≤; they differ only for a latency of exactly the bound, at 1 ns
// resolution). count = the in-range buckets read + the overflow, so le="+Inf" == _count always holds.
// Not real-time safe (reads all buckets into a vector); safe while the loop writes.
LatencyBuckets latency_buckets(const rt::TimingHistogram& histogram, const std::vector<double>& bounds_us);

struct MetricsSample {
  StatusSnapshot status;
  LatencyBuckets wakeup;
  std::map<std::string, std::uint64_t> faults_by_cause;  // faults since the daemon started, by fault code
};

struct BuildInfo {
  std::string version;
  std::string git;
};
// The version and git commit this aero2d was built from (git: "unknown" outside a checkout).
BuildInfo build_info();

// Every family, with HELP text, in a stable order. Not real-time safe.
std::vector<prometheus::MetricFamily> metric_families(const MetricsSample& sample, const BuildInfo& build);

}  // namespace aero2::daemon
