// `identify`: the identification experiment as a controller (docs/daemon.md "The identification experiment").
// It plays one ExcitationPlan from the tick it is started (reset()): open loop, the plan's voltage itself;
// closed loop, LQI holding the plan's set point plus the plan's voltage. After the plan's last tick it
// commands 0 V and says it has finished (progress()); aero2d then disarms the loop (0 V) and writes the
// experiment's sidecar.
//
// The loop's safety layer stays under it like under every controller: the clamp at loop.voltage_limit, the
// braking-envelope filter (docs/safety.md) and the pitch trip. The recording's voltage_v is what the loop
// applied after them, and its safety_limited column marks the ticks the filter changed.
//
// Closed loop: the LQI is given the applied voltage minus the excitation it did not ask for, so its
// anti-windup sees only what the safety filter held back; its observer then takes the excitation for a
// disturbance at the input and its slow part is rejected like one, which keeps the beam at the set point,
// while the excitation above the loop's bandwidth reaches the plant.
//
// Not one of the tracking controllers: the registry marks it an experiment (controller_registry.hpp), so
// `controller:`, aero2-eval's "all" and the control socket's `select` leave it out; aero2d's `identify`
// command starts it.
//
// Construction allocates (the plans' tables, the LQI's design); choose_plan() is for a non-RT thread while
// the controller is not running; reset(), update(), track() and progress() are real-time safe.
#pragma once

#include <atomic>
#include <cstdint>
#include <vector>

#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/excitation_plan.hpp"
#include "aero2/controllers/lqi_controller.hpp"

namespace aero2::ctl {

// The `identify` plug-in's settings (identify_plugin.cpp): the plans of `identification:` and the LQI that
// holds a closed-loop plan's set point (controllers.lqi's design). SystemConfig::section<IdentifySettings>(
// "identify").plans is what aero2d's `identify` and aero2-eval's identification run play.
struct IdentifySettings {
  IdentificationParams plans;
  LqiParams lqi;
};

class IdentificationController final : public Controller {
 public:
  // base_period_s: the loop's, in which the plans count their ticks. The controller runs every base tick.
  IdentificationController(const IdentificationParams& params, const LqiParams& lqi, double base_period_s);

  std::string_view name() const noexcept override { return "identify"; }
  double period_s() const noexcept override { return period_s_; }
  void reset(const ControlInput& input) noexcept override;
  ControlOutput update(const ControlInput& input) noexcept override;
  // The inner LQI follows the plant, so that a closed-loop plan starts from its tracked state.
  void track(const ControlInput& input) noexcept override;
  // Its first output is the plan's, not the applied voltage.
  bool bumpless() const noexcept override { return false; }

  std::size_t plan_count() const noexcept { return plans_.size(); }
  const ExcitationPlan& plan(std::size_t index) const { return plans_.at(index); }
  // Which plan the next reset() starts. Any thread (an atomic); throws std::out_of_range.
  void choose_plan(std::size_t index);

  struct Progress {
    int plan = -1;                 // the plan started last (-1: none since construction)
    std::uint64_t start_tick = 0;  // its first tick, in the loop's ticks (loop time / base period)
    std::uint64_t played = 0;      // ticks played so far (the last update's plan tick + 1)
    bool finished = false;         // every tick of the plan has been played; the output is 0 V since
  };
  // Any thread (atomics; the fields are each current, not necessarily of one tick).
  Progress progress() const noexcept;

 private:
  std::vector<ExcitationPlan> plans_;
  LqiController lqi_;
  double period_s_;
  const ExcitationPlan* running_ = nullptr;  // RT thread
  double start_time_s_ = 0.0;                // RT thread
  double last_excitation_v_ = 0.0;           // RT thread: the excitation in the last output
  std::atomic<int> chosen_{0};
  std::atomic<int> started_plan_{-1};
  std::atomic<std::uint64_t> start_tick_{0};
  std::atomic<std::uint64_t> played_{0};
  std::atomic<bool> finished_{false};
};

}  // namespace aero2::ctl
