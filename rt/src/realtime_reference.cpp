#include "aero2/rt/realtime_reference.hpp"

#include <stdexcept>

namespace aero2::rt {

ReferencePlayer::ReferencePlayer(std::vector<ReferenceProfile> profiles, double base_period_s,
                                 double initial_rad)
    : profiles_(std::move(profiles)), period_s_(base_period_s), constant_(initial_rad) {
  if (!(base_period_s > 0.0)) throw std::invalid_argument("ReferencePlayer: base period must be > 0");
  published_reference_.store(initial_rad);
}

bool ReferencePlayer::request_constant(double reference_rad) {
  std::lock_guard lock(producer_mutex_);
  return requests_.try_push(Request{-1, reference_rad});
}

bool ReferencePlayer::request_profile(std::size_t index) {
  if (index >= profiles_.size()) throw std::out_of_range("ReferencePlayer: no such profile");
  std::lock_guard lock(producer_mutex_);
  return requests_.try_push(Request{static_cast<int>(index), 0.0});
}

std::optional<std::size_t> ReferencePlayer::find(std::string_view name) const noexcept {
  for (std::size_t i = 0; i < profiles_.size(); ++i) {
    if (profiles_[i].name() == name) return i;
  }
  return std::nullopt;
}

double ReferencePlayer::reference_at(std::uint64_t tick) noexcept {
  Request r;
  while (requests_.try_pop(r)) {
    profile_ = r.profile;
    if (r.profile < 0) {
      constant_ = r.value;
    } else {
      profile_start_tick_ = tick;
    }
  }
  double value = constant_;
  double elapsed = 0.0;
  if (profile_ >= 0) {
    elapsed = static_cast<double>(tick - profile_start_tick_) * period_s_;
    value = profiles_[static_cast<std::size_t>(profile_)].value_at(elapsed);
  }
  published_reference_.store(value, std::memory_order_relaxed);
  published_elapsed_s_.store(elapsed, std::memory_order_relaxed);
  published_profile_.store(profile_, std::memory_order_release);
  return value;
}

ReferencePlayer::Status ReferencePlayer::status() const noexcept {
  Status s;
  s.profile = published_profile_.load(std::memory_order_acquire);
  s.reference_rad = published_reference_.load(std::memory_order_relaxed);
  s.profile_elapsed_s = published_elapsed_s_.load(std::memory_order_relaxed);
  if (s.profile >= 0) {
    s.profile_finished = s.profile_elapsed_s >= profiles_[static_cast<std::size_t>(s.profile)].duration_s();
  }
  return s;
}

}  // namespace aero2::rt
