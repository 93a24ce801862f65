// A bounded single-producer single-consumer lock-free ring, the hand-off from the RT thread to non-RT threads
// (telemetry, recording). Storage is allocated once in the constructor. try_push() and try_pop() are
// wait-free and real-time safe; a full queue makes try_push() return false so the producer can count a drop
// and never blocks.
#pragma once

#include <atomic>
#include <cstddef>
#include <new>
#include <optional>
#include <stdexcept>
#include <vector>

namespace aero2::base {

template <typename T>
class SpscQueue {
 public:
  explicit SpscQueue(std::size_t capacity) : slots_(round_up_pow2(capacity + 1)), mask_(slots_.size() - 1) {
    if (capacity == 0) throw std::invalid_argument("SpscQueue capacity must be > 0");
  }

  // Producer side.
  bool try_push(const T& value) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    const std::size_t next = (head + 1) & mask_;
    if (next == tail_cache_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (next == tail_cache_) return false;
    }
    slots_[head] = value;
    head_.store(next, std::memory_order_release);
    return true;
  }

  // Consumer side.
  bool try_pop(T& out) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_cache_) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail == head_cache_) return false;
    }
    out = slots_[tail];
    tail_.store((tail + 1) & mask_, std::memory_order_release);
    return true;
  }

  std::size_t capacity() const noexcept { return slots_.size() - 1; }
  // Approximate (exact when called from either end while the other is idle).
  std::size_t size() const noexcept {
    return (head_.load(std::memory_order_acquire) - tail_.load(std::memory_order_acquire)) & mask_;
  }

 private:
  static std::size_t round_up_pow2(std::size_t n) {
    std::size_t p = 1;
    while (p < n) p <<= 1;
    return p;
  }

  std::vector<T> slots_;
  std::size_t mask_;
  alignas(64) std::atomic<std::size_t> head_{0};
  alignas(64) std::size_t tail_cache_ = 0;  // producer's view of tail
  alignas(64) std::atomic<std::size_t> tail_{0};
  alignas(64) std::size_t head_cache_ = 0;  // consumer's view of head
};

}  // namespace aero2::base
