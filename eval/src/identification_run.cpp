#include "aero2/eval/identification_run.hpp"

#include <cmath>
#include <string>

#include "aero2/controllers/identification_controller.hpp"
#include "aero2/rt/loop_lifecycle.hpp"

namespace aero2::eval {

IdentificationRun run_identification_virtual(const config::SystemConfig& config, std::string_view plan,
                                             double tail_s) {
  const auto& plans = config.section<ctl::IdentifySettings>("identify").plans;
  const std::string name = plan.empty() ? plans.default_plan : std::string(plan);
  const auto index = plans.find(name);
  if (!index) {
    throw config::ConfigError(config.file.string() + ": identification.plans: no plan '" + name + "'");
  }
  auto controller = config::make_controller(config, "identify");
  auto& identify = dynamic_cast<ctl::IdentificationController&>(*controller);
  identify.choose_plan(*index);
  auto backend = config::make_sim_backend(config);
  ctl::Controller* slots[] = {controller.get()};
  rt::LoopLifecycle lifecycle(config.loop, *backend, slots, 0, ctl::ExecutionMode::virtual_clock);
  lifecycle.configure();
  lifecycle.activate();

  IdentificationRun out;
  out.plan = identify.plan(*index).spec();
  const std::uint64_t plan_ticks = identify.plan(*index).ticks();
  const auto tail = static_cast<std::uint64_t>(std::llround(tail_s / config.loop.base_period_s));
  out.first_tick = 0;
  out.last_tick = plan_ticks - 1;
  // Reference 0 throughout; disarmed (0 V) from the tick after the plan's last, as aero2d ends the
  // experiment.
  rt::VirtualRunOptions options;
  options.ticks = plan_ticks + tail;
  options.disarm_tick = plan_ticks;
  out.run = lifecycle.run_virtual(rt::ReferenceProfile::constant(0.0, 1.0), options);
  if (out.run.faulted && !out.run.samples.empty() && out.run.samples.back().tick < out.last_tick)
    out.last_tick = out.run.samples.back().tick;
  lifecycle.cleanup();
  return out;
}

}  // namespace aero2::eval
