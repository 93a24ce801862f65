// The simulated-plant backend: sim_backend's SimPlant behind the HAL interface. Time comes from the loop, so
// the same backend runs under the virtual clock (evaluation, CI) and the real clock (the daemon).
#pragma once

#include "aero2/hal/backend.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::hal {

struct SimBackendParams {
  sim::PlantParams plant;
  sim::PlantState initial;  // where the beam rests when configured (default: at rest at 0)
};

class SimBackend final : public Backend {
 public:
  explicit SimBackend(const SimBackendParams& params);

  std::string_view name() const noexcept override { return "sim"; }
  bool physical() const noexcept override { return false; }
  void configure() override;
  void activate() override;
  IoStatus read(double now_s, Measurement& out) noexcept override;
  IoStatus write(const Command& command) noexcept override;
  void deactivate() noexcept override;
  void cleanup() noexcept override;
  const Fault& fault() const noexcept override { return fault_; }
  int pitch_counts_per_rev() const noexcept override { return params_.plant.encoder_counts_per_rev; }

  // For tests and the evaluation: the plant itself.
  const sim::SimPlant& plant() const { return plant_; }
  bool amplifiers_enabled() const { return enabled_; }

 private:
  SimBackendParams params_;
  sim::SimPlant plant_;
  Fault fault_;
  double held_voltage_ = 0.0;  // what the amplifier outputs until the next write
  double last_time_s_ = 0.0;
  bool configured_ = false;
  bool enabled_ = false;
};

}  // namespace aero2::hal
