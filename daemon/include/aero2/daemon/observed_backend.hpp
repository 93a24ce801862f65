// A pass-through HAL backend that remembers what reached the plant: the last voltage written and whether the
// amplifiers are enabled. aero2d wraps every backend in it so that its exit report ("last command 0.000 V,
// amplifiers off"), the final telemetry datagram and the tests observe the command actually written, which
// the backends themselves do not log.
//
// Forwarding is real-time safe where the wrapped call is; the observers are relaxed atomics, readable from
// any thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>

#include "aero2/hal/backend.hpp"

namespace aero2::daemon {

class ObservedBackend final : public hal::Backend {
 public:
  explicit ObservedBackend(std::unique_ptr<hal::Backend> inner) : inner_(std::move(inner)) {}

  std::string_view name() const noexcept override { return inner_->name(); }
  bool physical() const noexcept override { return inner_->physical(); }
  void configure() override { inner_->configure(); }
  void activate() override {
    inner_->activate();
    amplifiers_.store(true, std::memory_order_relaxed);
  }
  hal::IoStatus read(double now_s, hal::Measurement& out) noexcept override {
    return inner_->read(now_s, out);
  }
  hal::IoStatus write(const hal::Command& command) noexcept override {
    const hal::IoStatus s = inner_->write(command);
    last_command_.store(command.voltage, std::memory_order_relaxed);
    writes_.store(writes_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    return s;
  }
  void deactivate() noexcept override {
    inner_->deactivate();
    amplifiers_.store(false, std::memory_order_relaxed);
  }
  void cleanup() noexcept override {
    inner_->cleanup();
    amplifiers_.store(false, std::memory_order_relaxed);
  }
  const hal::Fault& fault() const noexcept override { return inner_->fault(); }
  int pitch_counts_per_rev() const noexcept override { return inner_->pitch_counts_per_rev(); }

  double last_command() const noexcept { return last_command_.load(std::memory_order_relaxed); }
  std::uint64_t writes() const noexcept { return writes_.load(std::memory_order_relaxed); }
  bool amplifiers_enabled() const noexcept { return amplifiers_.load(std::memory_order_relaxed); }
  hal::Backend& inner() noexcept { return *inner_; }

 private:
  std::unique_ptr<hal::Backend> inner_;
  std::atomic<double> last_command_{0.0};
  std::atomic<std::uint64_t> writes_{0};
  std::atomic<bool> amplifiers_{false};
};

}  // namespace aero2::daemon
