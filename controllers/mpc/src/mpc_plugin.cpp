// The `mpc` plug-in (plugin.hpp): controllers.mpc, the paper's MPC on Ipopt and its NMPC variant
// (docs/mpc.md, "Configuration reference").
#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/controllers/mpc_params.hpp"
#include "aero2/controllers/plugin.hpp"

namespace aero2::ctl {

ControllerPlugin mpc_plugin();

ControllerPlugin mpc_plugin() {
  ControllerPlugin p;
  p.name = "mpc";
  p.description = "linear MPC on Ipopt, 20 ms; NMPC with controllers.mpc.model: nonlinear (docs/mpc.md)";
  p.doc_file = "docs/mpc.md";
  p.doc_heading = "## 9. Configuration reference (`controllers.mpc`)";
  p.costly = true;
  p.schema = {
      {"period_ms", "number [0.1, 1000]", "20", "controller period (a multiple of the base tick)"},
      {"model", "linear | nonlinear", "linear", "linear (the paper) or nonlinear (NMPC)"},
      {"horizon", "integer [1, 1000]", "60", "prediction horizon N"},
      {"Q", "2 or 4 numbers", "[10, 1]", "diagonal, or 2×2 row-major; symmetric PSD, Q[0][0] > 0"},
      {"R", "number > 0", "0.01", "input weight"},
      {"input_limit", "number (0, loop.voltage_limit]", "loop.voltage_limit", "input bound [V]", true, "20"},
      {"observer.method", "poles | kalman", "poles", "observer design"},
      {"observer.poles", "3 numbers < 0, distinct", "[-5, -6, -7]", "continuous-time observer poles [rad/s]"},
      {"observer.process_noise", "3 numbers ≥ 0", "[1e-7, 1e-5, 1e-6]", "kalman: variances on [θ, ω, d]"},
      {"observer.measurement_noise", "number > 0", "3e-6", "kalman: pitch variance [rad²]"},
      {"constraints.pitch_range_deg", "[min, max]", "off", "soft range on y = θ + d̂", true, "[-30, 30]"},
      {"constraints.pitch_rate_limit_deg_s", "number > 0", "off", "soft |ω| bound", true, "200"},
      {"constraints.slack_weights", "2 numbers > 0", "[1000, 1000]", "slack penalties ρ₁, ρ₂"},
      {"constraints.target_margin_deg", "number [0, 10]", "0.2", "target clamped inside the range"},
      {"solver.formulation", "auto | condensed | sparse", "auto", "decision variables (NMPC: sparse)"},
      {"solver.linear_solver", "auto | dense | mumps", "auto", "Ipopt's KKT solver"},
      {"solver.max_iter", "integer [1, 3000]", "40", "Ipopt iterations"},
      {"solver.deadline_fraction", "number [0.01, 0.95]", "0.75", "CPU budget of a solve / period"},
      {"solver.thread_priority", "integer [0, 98], below rt.priority", "0", "solver thread priority"},
      {"solver.tol", "number [1e-12, 1e-2]", "1e-8", "Ipopt tol"},
      {"solver.warm_start", "boolean", "true", "shifted warm start"},
      {"solver.mu_strategy", "adaptive | monotone", "adaptive", "Ipopt's barrier strategy"},
      {"solver.warm_start_mu", "number [1e-12, 1]", "1e-4", "mu_init of a warm start"},
      {"solver.restart_target_change_v", "number [0, 1000]", "0.5", "fresh start when u_ss moved more"},
      {"solver.ipopt_timers", "cached | real", "cached", "Ipopt's timers"},
      {"solver.virtual_clock_budget", "iterations | cpu_time", "iterations",
       "deadline under the virtual clock"},
  };
  p.parse = parser<MpcParams>([](const config::ConfigNode& section, const LoopFacts& facts,
                                 const ControllerSections&) { return parse_mpc(section, facts); });
  p.make = factory<MpcParams>([](const MpcParams& s, const LoopFacts&) -> std::unique_ptr<Controller> {
    return std::make_unique<MpcController>(s);
  });
  // Ipopt itself keeps no shared state (3.11 made its global tag counter thread-local); MUMPS does.
  p.solver_serialised =
      query<MpcParams>([](const MpcParams& s) { return kkt_solver_for(s) == KktSolver::mumps; });
  p.period_s = query<MpcParams>([](const MpcParams& s) { return s.period_s; });
  return p;
}

}  // namespace aero2::ctl
