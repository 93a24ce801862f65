#include "aero2/rt/reference_profile.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

namespace aero2::rt {

namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

bool finite(const ReferenceSegment& s) {
  return std::isfinite(s.duration_s) && std::isfinite(s.reference_rad) && std::isfinite(s.end_rad) &&
         std::isfinite(s.amplitude_rad) && std::isfinite(s.f0_hz) && std::isfinite(s.f1_hz) &&
         std::isfinite(s.phase_rad);
}

bool is_chirp(SegmentKind k) {
  return k == SegmentKind::chirp_linear || k == SegmentKind::chirp_exponential;
}

}  // namespace

const char* to_string(SegmentKind kind) noexcept {
  switch (kind) {
    case SegmentKind::hold:
      return "hold";
    case SegmentKind::ramp:
      return "ramp";
    case SegmentKind::sine:
      return "sine";
    case SegmentKind::chirp_linear:
      return "chirp (linear)";
    case SegmentKind::chirp_exponential:
      return "chirp (exponential)";
  }
  return "?";
}

ReferenceSegment ReferenceSegment::hold(double duration_s, double value_rad) {
  return ReferenceSegment{duration_s, value_rad};
}

ReferenceSegment ReferenceSegment::ramp(double duration_s, double from_rad, double to_rad) {
  ReferenceSegment s{duration_s, from_rad, SegmentKind::ramp};
  s.end_rad = to_rad;
  return s;
}

ReferenceSegment ReferenceSegment::sine(double duration_s, double offset_rad, double amplitude_rad,
                                        double frequency_hz, double phase_rad) {
  ReferenceSegment s{duration_s, offset_rad, SegmentKind::sine};
  s.amplitude_rad = amplitude_rad;
  s.f0_hz = frequency_hz;
  s.f1_hz = frequency_hz;
  s.phase_rad = phase_rad;
  return s;
}

ReferenceSegment ReferenceSegment::chirp(double duration_s, double offset_rad, double amplitude_rad,
                                         double f0_hz, double f1_hz, bool exponential, double phase_rad) {
  ReferenceSegment s{duration_s, offset_rad,
                     exponential ? SegmentKind::chirp_exponential : SegmentKind::chirp_linear};
  s.amplitude_rad = amplitude_rad;
  s.f0_hz = f0_hz;
  s.f1_hz = f1_hz;
  s.phase_rad = phase_rad;
  return s;
}

double ReferenceSegment::value(double tau) const noexcept {
  // A hold returns its value untouched: the paper's profiles are bit-for-bit what they were.
  if (kind == SegmentKind::hold) return reference_rad;
  tau = std::clamp(tau, 0.0, duration_s);
  switch (kind) {
    case SegmentKind::hold:
      break;
    case SegmentKind::ramp:
      return reference_rad + (end_rad - reference_rad) * (tau / duration_s);
    case SegmentKind::sine:
      return reference_rad + amplitude_rad * std::sin(kTwoPi * f0_hz * tau + phase_rad);
    case SegmentKind::chirp_linear: {
      // Instantaneous frequency f(τ) = f0 + (f1 − f0)·τ/T; the phase is its integral.
      const double phase = kTwoPi * (f0_hz * tau + 0.5 * (f1_hz - f0_hz) * tau * tau / duration_s);
      return reference_rad + amplitude_rad * std::sin(phase + phase_rad);
    }
    case SegmentKind::chirp_exponential: {
      // f(τ) = f0·k^(τ/T), k = f1/f0; phase 2π·f0·T·(k^(τ/T) − 1)/ln k (2π·f0·τ when k = 1).
      const double ln_k = std::log(f1_hz / f0_hz);
      const double phase = ln_k == 0.0
                               ? kTwoPi * f0_hz * tau
                               : kTwoPi * f0_hz * duration_s * std::expm1(ln_k * tau / duration_s) / ln_k;
      return reference_rad + amplitude_rad * std::sin(phase + phase_rad);
    }
  }
  return reference_rad;
}

double ReferenceSegment::rate(double tau) const noexcept {
  tau = std::clamp(tau, 0.0, duration_s);
  switch (kind) {
    case SegmentKind::hold:
      return 0.0;
    case SegmentKind::ramp:
      return (end_rad - reference_rad) / duration_s;
    case SegmentKind::sine:
      return amplitude_rad * kTwoPi * f0_hz * std::cos(kTwoPi * f0_hz * tau + phase_rad);
    case SegmentKind::chirp_linear: {
      const double f = f0_hz + (f1_hz - f0_hz) * tau / duration_s;
      const double phase = kTwoPi * (f0_hz * tau + 0.5 * (f1_hz - f0_hz) * tau * tau / duration_s);
      return amplitude_rad * kTwoPi * f * std::cos(phase + phase_rad);
    }
    case SegmentKind::chirp_exponential: {
      const double ln_k = std::log(f1_hz / f0_hz);
      const double growth = std::exp(ln_k * tau / duration_s);
      const double phase = ln_k == 0.0
                               ? kTwoPi * f0_hz * tau
                               : kTwoPi * f0_hz * duration_s * std::expm1(ln_k * tau / duration_s) / ln_k;
      return amplitude_rad * kTwoPi * f0_hz * growth * std::cos(phase + phase_rad);
    }
  }
  return 0.0;
}

ReferenceProfile::ReferenceProfile(std::string name, std::vector<ReferenceSegment> segments)
    : name_(std::move(name)), segments_(std::move(segments)) {
  if (segments_.empty()) throw std::invalid_argument("reference profile '" + name_ + "' has no segments");
  if (segments_.size() > kMaxSegments) {
    throw std::invalid_argument("reference profile '" + name_ + "' has " + std::to_string(segments_.size()) +
                                " segments, more than the " + std::to_string(kMaxSegments) +
                                " a profile holds");
  }
  ends_.reserve(segments_.size());
  for (const auto& s : segments_) {
    if (!finite(s)) throw std::invalid_argument("reference profile '" + name_ + "': a non-finite parameter");
    if (!(s.duration_s > 0.0))
      throw std::invalid_argument("reference profile segment with non-positive duration");
    if (is_chirp(s.kind) && !(s.f0_hz > 0.0 && s.f1_hz > 0.0))
      throw std::invalid_argument("reference profile '" + name_ + "': a chirp's frequencies must be > 0");
    if (s.kind != SegmentKind::hold) piecewise_constant_ = false;
    total_s_ += s.duration_s;
    ends_.push_back(total_s_);
  }
}

ReferenceProfile ReferenceProfile::paper_80s() {
  constexpr double kDeg = std::numbers::pi / 180.0;
  std::vector<ReferenceSegment> segs;
  for (double deg : {0.0, 5.0, -5.0, 20.0, -20.0, 40.0, -40.0, 0.0}) segs.push_back({10.0, deg * kDeg});
  return ReferenceProfile("profile80", std::move(segs));
}

ReferenceProfile ReferenceProfile::step(double target_rad, double before_s, double after_s) {
  return ReferenceProfile("step", {{before_s, 0.0}, {after_s, target_rad}});
}

ReferenceProfile ReferenceProfile::constant(double reference_rad, double duration_s) {
  return ReferenceProfile("constant", {{duration_s, reference_rad}});
}

std::size_t ReferenceProfile::index_at(double t) const noexcept {
  // The first segment that ends after t (a segment owns [start, end)); size() past the end (and for NaN).
  return static_cast<std::size_t>(std::upper_bound(ends_.begin(), ends_.end(), t) - ends_.begin());
}

double ReferenceProfile::value_at(double t) const noexcept {
  if (segments_.empty()) return 0.0;
  const std::size_t i = index_at(t);
  if (i >= segments_.size()) return segments_.back().end_value();
  return segments_[i].value(t - segment_start_s(i));
}

double ReferenceProfile::rate_at(double t) const noexcept {
  if (segments_.empty() || !(t >= 0.0)) return 0.0;
  const std::size_t i = index_at(t);
  if (i >= segments_.size()) return 0.0;
  return segments_[i].rate(t - segment_start_s(i));
}

void ReferenceProfile::sample(double t0, double dt, std::span<double> out) const noexcept {
  for (std::size_t k = 0; k < out.size(); ++k) out[k] = value_at(t0 + static_cast<double>(k) * dt);
}

std::vector<SetPointChange> ReferenceProfile::set_point_changes() const {
  if (!piecewise_constant_) {
    throw std::logic_error("reference profile '" + name_ +
                           "' is not piecewise constant: it has no set points");
  }
  std::vector<SetPointChange> out;
  for (std::size_t i = 1; i < segments_.size(); ++i) {
    const double from = segments_[i - 1].reference_rad;
    const double to = segments_[i].reference_rad;
    if (from == to) {
      if (!out.empty()) out.back().hold_s += segments_[i].duration_s;
      continue;
    }
    out.push_back({segment_start_s(i), from, to, segments_[i].duration_s});
  }
  return out;
}

}  // namespace aero2::rt
