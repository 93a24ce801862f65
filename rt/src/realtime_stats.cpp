#include "aero2/rt/realtime_stats.hpp"

#include <algorithm>
#include <array>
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
  double out = 0.0;
  quantiles_us({&q, 1}, {&out, 1});
  return out;
}

void TimingHistogram::quantiles_us(std::span<const double> qs, std::span<double> out) const noexcept {
  std::uint64_t total = overflow_.load(std::memory_order_relaxed);
  for (std::size_t i = 0; i < buckets_; ++i) total += counts_[i].load(std::memory_order_relaxed);
  const std::size_t n = std::min(qs.size(), out.size());
  if (total == 0) {
    for (std::size_t k = 0; k < n; ++k) out[k] = 0.0;
    return;
  }
  // Each quantile is the smallest bucket whose cumulative count reaches ceil(q·total) (at least one sample);
  // one walk over the buckets answers all of them (a status asks p50 and p99 of five histograms).
  const double beyond = static_cast<double>(max_ns_.load(std::memory_order_relaxed)) * 1e-3;
  std::array<std::uint64_t, 8> target{};
  std::array<bool, 8> found{};
  const std::size_t m = std::min(n, target.size());
  for (std::size_t k = 0; k < m; ++k) {
    const double q = std::clamp(qs[k], 0.0, 1.0);
    target[k] =
        std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::ceil(q * static_cast<double>(total))));
    out[k] = beyond;
  }
  for (std::size_t k = m; k < n; ++k) out[k] = quantile_us(qs[k]);  // beyond 8: one walk each
  std::size_t left = m;
  std::uint64_t cumulative = 0;
  for (std::size_t i = 0; i < buckets_ && left > 0; ++i) {
    cumulative += counts_[i].load(std::memory_order_relaxed);
    for (std::size_t k = 0; k < m; ++k) {
      if (found[k] || cumulative < target[k]) continue;
      found[k] = true;
      --left;
      out[k] = static_cast<double>(static_cast<std::int64_t>(i) * bucket_ns_) * 1e-3;
    }
  }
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
  const std::array<double, 2> qs{0.50, 0.99};
  std::array<double, 2> values{};
  quantiles_us(qs, values);
  s.p50_us = values[0];
  s.p99_us = values[1];
  return s;
}

std::vector<std::uint64_t> TimingHistogram::buckets() const {
  std::vector<std::uint64_t> out(buckets_);
  for (std::size_t i = 0; i < buckets_; ++i) out[i] = counts_[i].load(std::memory_order_relaxed);
  return out;
}

RealtimeStats::RealtimeStats() = default;

}  // namespace aero2::rt
