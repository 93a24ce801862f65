// The hand-off between the RT thread and the MPC's solver thread: a wait-free "latest value" mailbox
// (a triple buffer) for one producer and one consumer.
//
// The producer writes into its private slot and swaps it with the shared middle slot; the consumer swaps the
// middle slot with its private slot when a fresh value is there. Neither side ever waits for the other, takes
// a lock or makes a syscall, and a value is never torn: publish() and fetch() are real-time safe. An older
// value that the consumer has not fetched is overwritten — the consumer only ever wants the newest.
#pragma once

#include <atomic>
#include <cstdint>
#include <type_traits>

namespace aero2::base {

template <class T>
class LatestValue {
  static_assert(std::is_trivially_copyable_v<T>, "slots are plain data, copied on the RT thread");

 public:
  // Producer side. Real-time safe.
  void publish(const T& value) noexcept {
    slots_[back_] = value;
    const std::uint8_t previous =
        middle_.exchange(static_cast<std::uint8_t>(back_ | kFresh), std::memory_order_acq_rel);
    back_ = static_cast<std::uint8_t>(previous & kIndex);
  }

  // Consumer side: copies the newest value into out (the last one fetched if nothing new was published, a
  // value-initialised T before the first publish). Returns whether it is newer than the previous fetch.
  // Real-time safe.
  bool fetch(T& out) noexcept {
    bool fresh = false;
    if ((middle_.load(std::memory_order_acquire) & kFresh) != 0) {
      const std::uint8_t previous = middle_.exchange(front_, std::memory_order_acq_rel);
      front_ = static_cast<std::uint8_t>(previous & kIndex);
      fresh = true;
    }
    out = slots_[front_];
    return fresh;
  }

 private:
  static constexpr std::uint8_t kIndex = 3;
  static constexpr std::uint8_t kFresh = 4;
  T slots_[3]{};
  std::uint8_t back_ = 0;   // producer's private slot
  std::uint8_t front_ = 1;  // consumer's private slot
  std::atomic<std::uint8_t> middle_{2};
};

}  // namespace aero2::base
