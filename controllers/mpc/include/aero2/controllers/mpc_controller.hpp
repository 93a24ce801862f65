// The paper's MPC (§III-B) at 20 ms, solved with Ipopt, and its nonlinear variant (NMPC, `model: nonlinear`).
//
// Timing rule — the same in both execution modes, so that aero2-eval measures what the daemon does:
//
//   update k (time t_k, measurement y_k):
//     1. apply u_k, the plan computed during the previous period (or, when that solve failed, reported a
//        non-optimal status, missed its budget or did not arrive in time, the saturated terminal-LQR law
//        u_ss − K (x̂_{k|k−1} − x_ss) — counted, status `fallback`);
//     2. observer (the paper's predictor form): x̂_{k+1|k} = Ã x̂_{k|k−1} + b̃ u_k + L (y_k − c̃' x̂_{k|k−1});
//     3. target from r_k and d̂_{k+1|k}; solve the QP from x̂_{k+1|k} for u_{k+1}, applied at update k+1.
//
// The solve therefore has a whole period. The measurement information is the paper's (u_k depends on y up
// to y_{k−1} through x̂_{k|k−1}, exactly as with the predictor observer solved without delay); what the rule
// adds is one period (20 ms) of delay on reference changes.
//
//   ExecutionMode::virtual_clock: step 3 solves inline, the result waits for update k+1.
//   ExecutionMode::real_time: step 3 posts the request to a solver thread started in prepare() (SCHED_OTHER);
//     update k+1 takes the result if it has arrived, else falls back. The RT thread never waits: the request
//     and the result travel through wait-free mailboxes (base/latest_value.hpp), update() never allocates.
//
// Construction designs the controller and sets up Ipopt (not real-time safe). reset() and update() are
// real-time safe in real_time mode; in virtual_clock mode update() runs Ipopt inline (it allocates), which is
// acceptable there because the virtual clock is not real time.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <limits>
#include <memory>
#include <thread>

#include "aero2/base/latest_value.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/mpc_design.hpp"
#include "aero2/controllers/mpc_params.hpp"
#include "aero2/controllers/mpc_solver.hpp"

namespace aero2::ctl {

// Per-solve times in a fixed histogram (2-µs buckets up to 40 ms, plus the exact maximum): recorded by the
// solving thread without allocation, read by anyone (relaxed atomics: a snapshot may be a few solves stale).
class SolveTimeHistogram {
 public:
  static constexpr double kBucketUs = 2.0;
  static constexpr std::size_t kBuckets = 20000;

  void record(double us) noexcept;
  std::uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  double max_us() const noexcept { return max_us_.load(std::memory_order_relaxed); }
  double mean_us() const noexcept;
  // Nearest-rank percentile, reported as the upper edge of its bucket (≤ 2 µs above the true value).
  double percentile_us(double p) const noexcept;
  void merge_into(std::array<std::uint64_t, kBuckets + 1>& counts) const noexcept;

 private:
  std::array<std::atomic<std::uint32_t>, kBuckets + 1> buckets_{};  // last: overflow
  std::atomic<std::uint64_t> count_{0};
  std::atomic<double> sum_us_{0.0};
  std::atomic<double> max_us_{0.0};
};

struct MpcSolveStats {
  std::uint64_t solves = 0;
  std::uint64_t optimal = 0;
  std::uint64_t acceptable = 0;
  std::uint64_t iteration_limit = 0;
  std::uint64_t deadline = 0;
  std::uint64_t failed = 0;
  std::uint64_t warm = 0;
  std::uint64_t late = 0;       // real time: no result for the step when update() needed it
  std::uint64_t fallbacks = 0;  // updates that applied the LQR law
  std::uint64_t iterations = 0;
  int max_iterations = 0;
  int max_deadline_iterations = 0;  // most iterations a solve stopped by the CPU budget had done
};

class MpcController final : public Controller {
 public:
  // Designs the controller and sets up Ipopt (first solve). Throws DesignError. Not real-time safe.
  explicit MpcController(const MpcParams& params);
  ~MpcController() override;

  std::string_view name() const noexcept override;
  double period_s() const noexcept override { return params_.period_s; }
  // Starts the solver thread in real_time mode. Not real-time safe.
  void prepare(ExecutionMode mode) override;
  // Observer at the model's equilibrium for the applied voltage, the disturbance explaining the rest of the
  // measured pitch; the first update applies input.applied_voltage (bumpless). Real-time safe.
  void reset(const ControlInput& input) noexcept override;
  ControlOutput update(const ControlInput& input) noexcept override;
  // Runs the observer at the controller's period on the measured pitch and the mean applied voltage of the
  // period (no solve: a few multiply-adds per tick). reset() then starts from the tracked estimate.
  void track(const ControlInput& input) noexcept override;
  std::uint64_t fallback_count() const noexcept override {
    return fallbacks_.load(std::memory_order_relaxed);
  }

  // Diagnostics; any thread (not real-time critical).
  MpcSolveStats solve_stats() const noexcept;
  const SolveTimeHistogram& solve_wall_us() const noexcept { return wall_us_; }
  const SolveTimeHistogram& solve_cpu_us() const noexcept { return cpu_us_; }
  const MpcParams& params() const noexcept { return params_; }
  const MpcDesign& design() const noexcept { return design_; }
  // RT-thread state (read it from the thread that calls update(), e.g. in tests).
  const Eigen::Vector3d& state_estimate() const noexcept { return x_hat_; }
  const SteadyTarget& target() const noexcept { return target_; }
  ExecutionMode mode() const noexcept { return mode_; }
  // The solver (virtual_clock only: in real_time the worker owns it). Not real-time safe.
  const MpcSolver& solver() const noexcept { return *solver_; }

  // Tests only (not real-time safe): in real_time mode, waits until the last posted request has been solved.
  bool wait_for_solver(double timeout_s) const;

 private:
  // Plain data (trivially copyable) for the wait-free mailboxes.
  struct Request {
    std::uint64_t seq = 0;
    bool cold = false;
    std::int64_t posted_ns = 0;  // steady_clock when the RT thread posted it
    double x0[2] = {0.0, 0.0};
    double x_ss[2] = {0.0, 0.0};
    double u_ss = 0.0;
    double disturbance = 0.0;
  };
  struct Result {
    std::uint64_t seq = 0;
    bool usable = false;
    double u = 0.0;
  };

  static SolveRequest to_solve_request(const Request& r) noexcept;
  // Open-loop prediction of [θ, ω, d] over dt (≤ one period) at the constant voltage u, on the continuous
  // form of the prediction model (RK4: at dt = period it agrees with the ZOH step to rounding). RT-safe.
  Eigen::Vector3d predict_for(const Eigen::Vector3d& x, double u, double dt) const noexcept;
  // Tracking: one observer step on the grid when a period since the last grid point is complete.
  void track_grid_step(const ControlInput& input) noexcept;
  void record(const SolveOutcome& outcome) noexcept;
  void worker_main();

  MpcParams params_;
  MpcDesign design_;
  std::unique_ptr<MpcSolver> solver_;
  ExecutionMode mode_ = ExecutionMode::virtual_clock;

  // RT-thread state.
  Eigen::Vector3d x_hat_ = Eigen::Vector3d::Zero();  // x̂_{k+1|k} after update k: [θ, ω, d]
  SteadyTarget target_{Eigen::Vector2d::Zero(), 0.0};
  double startup_u_ = 0.0;
  bool first_update_ = true;
  bool tracked_start_ = false;  // reset() continued from tracking (x̂ is current)
  bool cold_next_ = true;
  std::uint64_t seq_ = 0;  // sequence number of the last posted request
  // The observer's input to its last step in update(): x̂_{k|k−1}, y_k and t_k. Tracking that starts after
  // running continues the observer on that grid point (x̂_{k+1|k} assumed the voltage held until k+1; a
  // switch changes it).
  Eigen::Vector3d x_prev_ = Eigen::Vector3d::Zero();
  double pitch_prev_ = 0.0;
  double time_prev_ = 0.0;
  // Tracking (RT thread): loop time of the last track() call (NaN: running, or never tracked), the grid
  // point the estimate x_hat_ is valid at (x̂_{G|G−1}), the pitch measured there, and the integral of the
  // applied voltage since then [V·s].
  double track_time_ = std::numeric_limits<double>::quiet_NaN();
  double track_step_time_ = 0.0;
  double track_pitch_ = 0.0;
  double track_voltage_integral_ = 0.0;
  // The filtered estimate's gain, x̂_{k|k} = x̂_{k|k−1} + M (y_k − c̃'x̂_{k|k−1}), M = Ã⁻¹ L: what a takeover
  // between two grid points starts from before it predicts to the takeover tick.
  Eigen::Vector3d filter_gain_ = Eigen::Vector3d::Zero();
  bool has_estimate_ = false;  // x_hat_ came from an update or tracking (not the constructor's zero)
  Result inline_result_;       // virtual clock: the result waiting for the next update
  std::atomic<std::uint64_t> fallbacks_{0};
  std::atomic<std::uint64_t> late_{0};

  // Solver-thread state and statistics (written by the solving thread).
  base::LatestValue<Request> requests_;
  base::LatestValue<Result> results_;
  std::atomic<std::uint64_t> completed_seq_{0};
  std::atomic<bool> stop_{false};
  std::thread worker_;
  SolveTimeHistogram wall_us_;
  SolveTimeHistogram cpu_us_;
  std::array<std::atomic<std::uint64_t>, 5> status_counts_{};
  std::atomic<std::uint64_t> warm_count_{0};
  std::atomic<std::uint64_t> iteration_sum_{0};
  std::atomic<int> iteration_max_{0};
  std::atomic<int> deadline_iteration_max_{0};
};

}  // namespace aero2::ctl
