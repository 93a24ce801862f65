#include "aero2/controllers/ppo_observation.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace aero2::ctl {

namespace {
constexpr std::array<std::pair<ObservationTerm, std::string_view>, 4> kNames{{
    {ObservationTerm::delta_rad, "delta_rad"},
    {ObservationTerm::pitch_step_rad, "pitch_step_rad"},
    {ObservationTerm::pitch_rad, "pitch_rad"},
    {ObservationTerm::integral_rad_s, "integral_rad_s"},
}};
}  // namespace

std::string_view term_name(ObservationTerm term) noexcept {
  for (const auto& [t, n] : kNames) {
    if (t == term) return n;
  }
  return "?";
}

std::optional<ObservationTerm> term_from_name(std::string_view name) noexcept {
  for (const auto& [t, n] : kNames) {
    if (n == name) return t;
  }
  return std::nullopt;
}

std::string join_terms(std::span<const ObservationTerm> terms) {
  std::string s;
  for (const auto t : terms) {
    if (!s.empty()) s += ',';
    s += term_name(t);
  }
  return s;
}

std::vector<ObservationTerm> parse_terms(std::string_view text) {
  std::vector<ObservationTerm> out;
  std::size_t start = 0;
  while (start <= text.size()) {
    const std::size_t comma = std::min(text.find(',', start), text.size());
    std::string_view word = text.substr(start, comma - start);
    while (!word.empty() && word.front() == ' ') word.remove_prefix(1);
    while (!word.empty() && word.back() == ' ') word.remove_suffix(1);
    const auto term = term_from_name(word);
    if (!term) {
      throw std::invalid_argument("unknown observation term '" + std::string(word) +
                                  "' (known: delta_rad, pitch_step_rad, pitch_rad, integral_rad_s)");
    }
    if (std::find(out.begin(), out.end(), *term) != out.end()) {
      throw std::invalid_argument("observation term '" + std::string(word) + "' appears twice");
    }
    out.push_back(*term);
    start = comma + 1;
  }
  return out;
}

std::vector<ObservationTerm> paper_observation() {
  return {ObservationTerm::delta_rad, ObservationTerm::pitch_step_rad, ObservationTerm::pitch_rad};
}

PpoObservation::PpoObservation(std::span<const ObservationTerm> terms, double period_s,
                               double integral_limit_rad_s)
    : period_s_(period_s), integral_limit_(integral_limit_rad_s) {
  if (terms.empty() || terms.size() > kMaxTerms) throw std::invalid_argument("observation: 1 to 8 terms");
  if (!(period_s > 0.0) || !std::isfinite(period_s))
    throw std::invalid_argument("observation: period must be > 0");
  count_ = terms.size();
  std::copy(terms.begin(), terms.end(), terms_.begin());
  has_integral_ = std::find(terms.begin(), terms.end(), ObservationTerm::integral_rad_s) != terms.end();
  if (has_integral_ && !(integral_limit_ > 0.0 && std::isfinite(integral_limit_))) {
    throw std::invalid_argument("observation: the integral term needs a finite limit > 0");
  }
}

void PpoObservation::reset(double pitch_rad, double integral_rad_s) noexcept {
  previous_pitch_ = pitch_rad;
  integral_ = has_integral_ ? std::clamp(integral_rad_s, -integral_limit_, integral_limit_) : 0.0;
}

void PpoObservation::peek(double pitch_rad, double reference_rad, double integral_before,
                          std::span<double> out) const noexcept {
  const double delta = pitch_rad - reference_rad;
  const double integral =
      has_integral_ ? std::clamp(integral_before + delta * period_s_, -integral_limit_, integral_limit_)
                    : 0.0;
  for (std::size_t i = 0; i < count_ && i < out.size(); ++i) {
    switch (terms_[i]) {
      case ObservationTerm::delta_rad:
        out[i] = delta;
        break;
      case ObservationTerm::pitch_step_rad:
        out[i] = pitch_rad - previous_pitch_;
        break;
      case ObservationTerm::pitch_rad:
        out[i] = pitch_rad;
        break;
      case ObservationTerm::integral_rad_s:
        out[i] = integral;
        break;
    }
  }
}

void PpoObservation::observe(double pitch_rad, double reference_rad, std::span<double> out) noexcept {
  peek(pitch_rad, reference_rad, integral_, out);
  if (has_integral_) {
    integral_ =
        std::clamp(integral_ + (pitch_rad - reference_rad) * period_s_, -integral_limit_, integral_limit_);
  }
  previous_pitch_ = pitch_rad;
}

}  // namespace aero2::ctl
