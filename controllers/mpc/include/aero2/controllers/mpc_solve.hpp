// What one MPC solve is about (the request) and how it ended (the outcome): the types the solver
// (mpc_solver.hpp) and the problems it solves (src/mpc_problem.hpp) share, so that neither includes the
// other. Plain data; nothing here touches Ipopt.
#pragma once

#include <cstdint>

#include "aero2/controllers/mpc_design.hpp"

namespace aero2::ctl {

// What one solve is about: the initial state (the observer's one-step prediction), the steady-state target
// and the current disturbance estimate (it shifts the output constraints).
struct SolveRequest {
  Eigen::Vector2d x0 = Eigen::Vector2d::Zero();
  SteadyTarget target{Eigen::Vector2d::Zero(), 0.0};
  double disturbance = 0.0;
  bool cpu_budget = true;  // stop at the CPU budget (deadline_fraction × period); false: only max_iter
};

enum class SolveStatus : std::uint8_t {
  optimal,          // Ipopt: Solve_Succeeded
  acceptable,       // Ipopt: Solved_To_Acceptable_Level (converged to acceptable_tol); used, counted apart
  iteration_limit,  // max_iter reached: fallback
  deadline,         // the CPU budget ran out (our own check, or Ipopt's max_cpu_time): fallback
  failed,           // any other Ipopt status, or a non-finite answer: fallback
};

const char* to_string(SolveStatus s) noexcept;
inline bool usable(SolveStatus s) noexcept {
  return s == SolveStatus::optimal || s == SolveStatus::acceptable;
}

struct SolveOutcome {
  SolveStatus status = SolveStatus::failed;
  double u0 = 0.0;  // the first input of the plan (clamped to the input bound)
  int iterations = 0;
  int ipopt_status = 0;  // Ipopt's ApplicationReturnStatus
  double wall_us = 0.0;  // wall time of the solve (after taking the Ipopt mutex)
  double cpu_us = 0.0;   // CPU time of the solving thread
  bool warm = false;     // started from the shifted previous solution
};

}  // namespace aero2::ctl
