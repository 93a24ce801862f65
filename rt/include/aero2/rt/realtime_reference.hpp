// The reference the real-time loop follows: a constant set by the operator, or one of the preallocated
// reference profiles (the paper's 80-s run, its steps) played on the RT thread, tick by tick.
//
// Requests come from non-RT threads (the control socket) through a lock-free queue; reference_at() applies
// them at the start of a tick. Profiles are built before the loop starts, so playing one allocates nothing.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string_view>
#include <vector>

#include "aero2/base/spsc_queue.hpp"
#include "aero2/rt/reference_profile.hpp"

namespace aero2::rt {

class ReferencePlayer {
 public:
  // Not real-time safe (allocates the profiles and the request queue).
  ReferencePlayer(std::vector<ReferenceProfile> profiles, double base_period_s, double initial_rad = 0.0);

  // Non-RT requests, from any thread (serialised among themselves by a mutex the RT thread never touches).
  // Return false when the request queue is full (the RT thread is not consuming: the loop is not running).
  bool request_constant(double reference_rad);
  bool request_profile(std::size_t index);

  const std::vector<ReferenceProfile>& profiles() const noexcept { return profiles_; }
  std::optional<std::size_t> find(std::string_view name) const noexcept;

  // RT thread: applies pending requests and returns the reference for this tick. A profile starts at the
  // tick that applies its request and holds its last value after its end. Real-time safe.
  double reference_at(std::uint64_t tick) noexcept;

  struct Status {
    double reference_rad = 0.0;  // the value of the last tick
    int profile = -1;            // index of the profile playing (or finished), -1 for a constant
    double profile_elapsed_s = 0.0;
    bool profile_finished = false;
  };
  // Any thread; fields may be a tick apart.
  Status status() const noexcept;

 private:
  struct Request {
    int profile = -1;  // -1: constant
    double value = 0.0;
  };

  std::vector<ReferenceProfile> profiles_;
  double period_s_;
  base::SpscQueue<Request> requests_{64};
  std::mutex producer_mutex_;  // several non-RT producers share the single-producer queue
  // RT-thread state.
  int profile_ = -1;
  std::uint64_t profile_start_tick_ = 0;
  double constant_ = 0.0;
  // Published for status().
  std::atomic<double> published_reference_{0.0};
  std::atomic<int> published_profile_{-1};
  std::atomic<double> published_elapsed_s_{0.0};
};

}  // namespace aero2::rt
