#include "aero2/eval/identification_run.hpp"

#include <cmath>
#include <string>

#include "aero2/controllers/identification_controller.hpp"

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
  controller->prepare(ctl::ExecutionMode::virtual_clock);
  auto backend = config::make_sim_backend(config);
  ctl::Controller* slots[] = {controller.get()};
  rt::ControlLoop loop(config.loop, *backend, slots, 0);
  backend->configure();
  backend->activate();

  IdentificationRun out;
  out.plan = identify.plan(*index).spec();
  const std::uint64_t plan_ticks = identify.plan(*index).ticks();
  const auto tail = static_cast<std::uint64_t>(std::llround(tail_s / config.loop.base_period_s));
  out.first_tick = 0;
  out.last_tick = plan_ticks - 1;
  out.run.samples.reserve(plan_ticks + tail);
  loop.request_arm(true);
  for (std::uint64_t k = 0; k < plan_ticks + tail; ++k) {
    if (k == plan_ticks) loop.request_arm(false);  // aero2d's end of the experiment: 0 V from this tick
    const rt::LoopState state = loop.tick(k, 0.0);
    out.run.samples.push_back(loop.last());
    if (state == rt::LoopState::faulted) {
      out.run.faulted = true;
      out.run.fault = loop.fault();
      if (k < out.last_tick) out.last_tick = k;
      break;
    }
  }
  out.run.fallbacks = loop.fallback_count();
  backend->deactivate();
  backend->cleanup();
  return out;
}

}  // namespace aero2::eval
