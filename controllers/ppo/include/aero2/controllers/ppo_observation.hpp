// The PPO agent's observation, built by one piece of code for both the trainer's environment and the runtime
// controller, so a policy sees in the loop exactly what it saw in training.
//
// Terms (all in SI units, radians; the layout is recorded in the policy file's metadata):
//   delta_rad       Δ_t = θ_t − r_t                          (paper §III-C)
//   pitch_step_rad  θ_t − θ_{t−1}, over one controller period  (paper §III-C; not divided by the period)
//   pitch_rad       θ_t                                       (paper §III-C)
//   integral_rad_s  I_t = clamp(I_{t−1} + Δ_t·T, ±limit)       (beyond the paper: lets a policy remove the
//                                                              steady-state error of an unbalanced beam)
//
// Construction allocates; reset(), observe() and peek() are real-time safe.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace aero2::ctl {

enum class ObservationTerm : std::uint8_t { delta_rad, pitch_step_rad, pitch_rad, integral_rad_s };

std::string_view term_name(ObservationTerm term) noexcept;
std::optional<ObservationTerm> term_from_name(std::string_view name) noexcept;
// "delta_rad,pitch_step_rad,pitch_rad" ↔ terms. parse_terms throws std::invalid_argument naming the bad term
// (unknown, repeated or empty list).
std::string join_terms(std::span<const ObservationTerm> terms);
std::vector<ObservationTerm> parse_terms(std::string_view text);
// The paper's layout.
std::vector<ObservationTerm> paper_observation();

class PpoObservation {
 public:
  static constexpr std::size_t kMaxTerms = 8;

  // Throws std::invalid_argument for an empty/oversized layout, a period ≤ 0, or an integral term without a
  // positive limit.
  PpoObservation(std::span<const ObservationTerm> terms, double period_s, double integral_limit_rad_s);

  std::size_t size() const noexcept { return count_; }
  bool has_integral() const noexcept { return has_integral_; }

  // Starts an episode/activation at the current pitch: the first pitch step is 0 (bumpless).
  void reset(double pitch_rad, double integral_rad_s = 0.0) noexcept;
  // The observation for the current measurement; then remembers θ_t and I_t for the next period.
  void observe(double pitch_rad, double reference_rad, std::span<double> out) noexcept;
  // What observe() would return if the integral before this period were integral_before; no state change.
  void peek(double pitch_rad, double reference_rad, double integral_before,
            std::span<double> out) const noexcept;

  double previous_pitch() const noexcept { return previous_pitch_; }
  double integral() const noexcept { return integral_; }
  double integral_limit() const noexcept { return integral_limit_; }

 private:
  std::array<ObservationTerm, kMaxTerms> terms_{};
  std::size_t count_ = 0;
  bool has_integral_ = false;
  double period_s_ = 0.1;
  double integral_limit_ = 0.0;
  double previous_pitch_ = 0.0;
  double integral_ = 0.0;
};

}  // namespace aero2::ctl
