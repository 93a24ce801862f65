// In-product timing measurement for the real-time loop, after cyclictest and LinuxCNC's per-thread times:
// fixed-width histograms of the wake-up latency and of each stage's compute time, written by the RT thread
// and read at any time by non-RT threads (status, telemetry, the benchmark).
//
// record() is real-time safe (a relaxed load and store per bucket: one writer, no read-modify-write, no
// locks). The summaries are computed on the reader's side from the buckets; they do not allocate except
// buckets(), and never block the writer.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

namespace aero2::rt {

struct TimingSummary {
  std::uint64_t count = 0;
  double p50_us = 0.0;  // lower edge of the bucket holding the 50th percentile (cyclictest's convention)
  double p99_us = 0.0;
  double max_us = 0.0;  // exact
  double mean_us = 0.0;
  std::uint64_t overflow = 0;  // samples beyond the last bucket (counted in max and mean, not in a bucket)
};

class TimingHistogram {
 public:
  // buckets of bucket_ns each, covering [0, bucket_ns·buckets); larger values go to the overflow count.
  // Allocates: construct before the loop starts.
  TimingHistogram(std::int64_t bucket_ns, std::size_t buckets);

  // One writer only (the RT thread). Negative values count as 0. Real-time safe.
  void record(std::int64_t ns) noexcept {
    if (ns < 0) ns = 0;
    const auto index = static_cast<std::size_t>(ns / bucket_ns_);
    auto& cell = index < buckets_ ? counts_[index] : overflow_;
    cell.store(cell.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    sum_ns_.store(sum_ns_.load(std::memory_order_relaxed) + static_cast<std::uint64_t>(ns),
                  std::memory_order_relaxed);
    if (ns > max_ns_.load(std::memory_order_relaxed)) max_ns_.store(ns, std::memory_order_relaxed);
    count_.store(count_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
  }

  // Any thread, while the writer runs: a consistent-enough view (each bucket is exact, the set may be a tick
  // apart). Does not allocate; O(buckets).
  TimingSummary summary() const noexcept;
  // Quantile q in [0, 1] as the lower edge of its bucket, in µs (0 when empty). Beyond the last bucket: max.
  double quantile_us(double q) const noexcept;
  // out[k] = quantile_us(qs[k]) for every k: the first 8 in two passes over the buckets, the rest one each.
  void quantiles_us(std::span<const double> qs, std::span<double> out) const noexcept;
  // Bucket counts (for the benchmark's histogram dump). Not real-time safe.
  std::vector<std::uint64_t> buckets() const;
  std::int64_t bucket_ns() const noexcept { return bucket_ns_; }

 private:
  std::int64_t bucket_ns_;
  std::size_t buckets_;
  std::unique_ptr<std::atomic<std::uint64_t>[]> counts_;
  std::atomic<std::uint64_t> overflow_{0};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::uint64_t> sum_ns_{0};
  std::atomic<std::int64_t> max_ns_{0};
};

// Everything the runner measures. Counters have one writer (the RT thread) and any number of readers.
struct RealtimeStats {
  RealtimeStats();

  TimingHistogram wakeup{1000, 20000};     // wake-up latency: 1 µs buckets up to 20 ms (cyclictest's -h)
  TimingHistogram read{100, 10000};        // backend.read(): 0.1 µs buckets up to 1 ms
  TimingHistogram control{100, 10000};     // controller.update(), only ticks where it ran
  TimingHistogram write{100, 10000};       // backend.write()
  TimingHistogram tick{100, 20000};        // wake-up to the end of the tick's work (incl. hand-off to sinks)
  std::atomic<std::uint64_t> ticks{0};     // ticks executed
  std::atomic<std::uint64_t> overruns{0};  // ticks that ended after the next deadline
  std::atomic<std::uint64_t> skipped_periods{0};  // base periods skipped because of overruns
};

}  // namespace aero2::rt
