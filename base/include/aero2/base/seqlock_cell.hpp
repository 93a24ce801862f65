// The latest value of a trivially copyable record, published by one real-time writer and read by any number
// of non-RT readers (status replies, the watchdog): a sequence lock whose payload is stored as relaxed atomic
// words, so it is free of data races in the C++ memory model (Boehm, "Can seqlocks get along with programming
// language memory models?", 2012).
//
// publish() is wait-free and real-time safe: the writer never waits for readers. read() retries while a
// publish is in progress (readers only), and never allocates.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace aero2::base {

template <typename T>
class SeqlockCell {
  static_assert(std::is_trivially_copyable_v<T>, "SeqlockCell holds trivially copyable records only");

 public:
  SeqlockCell() { publish(T{}); }

  // One writer. Real-time safe.
  void publish(const T& value) noexcept {
    std::array<std::uint64_t, kWords> words{};
    std::memcpy(words.data(), static_cast<const void*>(&value), sizeof(T));
    const std::uint64_t s = seq_.load(std::memory_order_relaxed);
    seq_.store(s + 1, std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_release);
    for (std::size_t i = 0; i < kWords; ++i) words_[i].store(words[i], std::memory_order_relaxed);
    seq_.store(s + 2, std::memory_order_release);
  }

  // Any thread. Spins only while the writer is inside publish() (a few hundred nanoseconds).
  T read() const noexcept {
    std::array<std::uint64_t, kWords> words{};
    for (;;) {
      const std::uint64_t s1 = seq_.load(std::memory_order_acquire);
      if (s1 & 1U) continue;
      for (std::size_t i = 0; i < kWords; ++i) words[i] = words_[i].load(std::memory_order_relaxed);
      std::atomic_thread_fence(std::memory_order_acquire);
      if (seq_.load(std::memory_order_relaxed) == s1) break;
    }
    T out;
    std::memcpy(static_cast<void*>(&out), words.data(), sizeof(T));
    return out;
  }

  // Number of publishes so far (a heartbeat). Any thread.
  std::uint64_t version() const noexcept { return seq_.load(std::memory_order_acquire) / 2; }

 private:
  static constexpr std::size_t kWords = (sizeof(T) + sizeof(std::uint64_t) - 1) / sizeof(std::uint64_t);
  std::atomic<std::uint64_t> seq_{0};
  std::array<std::atomic<std::uint64_t>, kWords> words_{};
};

}  // namespace aero2::base
