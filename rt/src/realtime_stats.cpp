#include "aero2/rt/realtime_stats.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace aero2::rt {

TimingHistogram::TimingHistogram(std::int64_t bucket_ns, std::size_t buckets)
    : bucket_ns_(bucket_ns),
      buckets_(buckets),
      counts_(std::make_unique<std::atomic<std::uint64_t>[]>(buckets)) {
  if (bucket_ns <= 0 || buckets == 0) throw std::invalid_argument("TimingHistogram: empty range");
  for (std::size_t i = 0; i < buckets_; ++i) counts_[i].store(0, std::memory_order_relaxed);
}

double TimingHistogram::quantile_us(double q) const noexcept {
  std::uint64_t total = overflow_.load(std::memory_order_relaxed);
  for (std::size_t i = 0; i < buckets_; ++i) total += counts_[i].load(std::memory_order_relaxed);
  if (total == 0) return 0.0;
  q = std::clamp(q, 0.0, 1.0);
  // The smallest bucket whose cumulative count reaches ceil(q·total) (at least one sample).
  const auto target =
      std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::ceil(q * static_cast<double>(total))));
  std::uint64_t cumulative = 0;
  for (std::size_t i = 0; i < buckets_; ++i) {
    cumulative += counts_[i].load(std::memory_order_relaxed);
    if (cumulative >= target) return static_cast<double>(static_cast<std::int64_t>(i) * bucket_ns_) * 1e-3;
  }
  return static_cast<double>(max_ns_.load(std::memory_order_relaxed)) * 1e-3;
}

TimingSummary TimingHistogram::summary() const noexcept {
  TimingSummary s;
  s.count = count_.load(std::memory_order_acquire);
  s.overflow = overflow_.load(std::memory_order_relaxed);
  s.max_us = static_cast<double>(max_ns_.load(std::memory_order_relaxed)) * 1e-3;
  if (s.count > 0) {
    s.mean_us =
        static_cast<double>(sum_ns_.load(std::memory_order_relaxed)) * 1e-3 / static_cast<double>(s.count);
  }
  s.p50_us = quantile_us(0.50);
  s.p99_us = quantile_us(0.99);
  return s;
}

std::vector<std::uint64_t> TimingHistogram::buckets() const {
  std::vector<std::uint64_t> out(buckets_);
  for (std::size_t i = 0; i < buckets_; ++i) out[i] = counts_[i].load(std::memory_order_relaxed);
  return out;
}

RealtimeStats::RealtimeStats() = default;

}  // namespace aero2::rt
