#include "aero2/controllers/mpc_controller.hpp"

#include <pthread.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "aero2/base/rt_thread.hpp"

namespace aero2::ctl {

// ---------------------------------------------------------------------------------------------------------------
// SolveTimeHistogram

void SolveTimeHistogram::record(double us) noexcept {
  if (!std::isfinite(us) || us < 0.0) us = 0.0;
  const auto bucket = static_cast<std::size_t>(us / kBucketUs);
  buckets_[std::min(bucket, kBuckets)].fetch_add(1, std::memory_order_relaxed);
  count_.fetch_add(1, std::memory_order_relaxed);
  sum_us_.fetch_add(us, std::memory_order_relaxed);
  double prev = max_us_.load(std::memory_order_relaxed);
  while (us > prev && !max_us_.compare_exchange_weak(prev, us, std::memory_order_relaxed)) {
  }
}

double SolveTimeHistogram::mean_us() const noexcept {
  const auto n = count();
  return n == 0 ? 0.0 : sum_us_.load(std::memory_order_relaxed) / static_cast<double>(n);
}

double SolveTimeHistogram::percentile_us(double p) const noexcept {
  std::uint64_t total = 0;
  for (const auto& b : buckets_) total += b.load(std::memory_order_relaxed);
  if (total == 0) return 0.0;
  const auto rank =
      static_cast<std::uint64_t>(std::ceil(std::clamp(p, 0.0, 1.0) * static_cast<double>(total)));
  std::uint64_t seen = 0;
  for (std::size_t i = 0; i <= kBuckets; ++i) {
    seen += buckets_[i].load(std::memory_order_relaxed);
    if (seen >= std::max<std::uint64_t>(rank, 1)) {
      return i == kBuckets ? max_us() : std::min(max_us(), static_cast<double>(i + 1) * kBucketUs);
    }
  }
  return max_us();
}

void SolveTimeHistogram::merge_into(std::array<std::uint64_t, kBuckets + 1>& counts) const noexcept {
  for (std::size_t i = 0; i <= kBuckets; ++i) counts[i] += buckets_[i].load(std::memory_order_relaxed);
}

// ---------------------------------------------------------------------------------------------------------------
// MpcController

MpcController::MpcController(const MpcParams& params) : params_(params), design_(design_mpc(params)) {
  solver_ = std::make_unique<MpcSolver>(params_, design_);
  Eigen::Matrix3d a_aug = Eigen::Matrix3d::Identity();
  a_aug.topLeftCorner<2, 2>() = design_.a;
  filter_gain_ = a_aug.inverse() * design_.observer_gain;
}

Eigen::Vector3d MpcController::predict_for(const Eigen::Vector3d& x, double u, double dt) const noexcept {
  const auto& m = params_.model;
  const bool linear = params_.prediction == MpcModel::linear;
  const auto f = [&](double th, double om) {
    return -m.damping * om - m.gravity * (linear ? th : std::sin(th)) + m.input_gain * u;
  };
  const double k1t = x(1);
  const double k1w = f(x(0), x(1));
  const double k2t = x(1) + 0.5 * dt * k1w;
  const double k2w = f(x(0) + 0.5 * dt * k1t, k2t);
  const double k3t = x(1) + 0.5 * dt * k2w;
  const double k3w = f(x(0) + 0.5 * dt * k2t, k3t);
  const double k4t = x(1) + dt * k3w;
  const double k4w = f(x(0) + dt * k3t, k4t);
  return {x(0) + dt / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t),
          x(1) + dt / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w), x(2)};
}

MpcController::~MpcController() {
  stop_.store(true, std::memory_order_release);
  if (worker_.joinable()) worker_.join();
}

std::string_view MpcController::name() const noexcept {
  return params_.prediction == MpcModel::linear ? "mpc" : "nmpc";
}

void MpcController::prepare(ExecutionMode mode) {
  mode_ = mode;
  if (mode_ == ExecutionMode::real_time && !worker_.joinable()) {
    stop_.store(false, std::memory_order_release);
    worker_ = std::thread([this] { worker_main(); });
  }
}

void MpcController::worker_main() {
  // Below the RT loop whatever the creating thread had: an ordinary time-shared thread by default, or a
  // SCHED_FIFO priority below the loop's (solver.thread_priority) so that other processes' load cannot delay
  // the plan past its period. If the FIFO priority is not permitted, SCHED_OTHER it is (counted as late, if
  // it matters, in solve_stats()).
  base::name_thread(pthread_self(), "aero2-mpc");
  if (!base::try_set_fifo_priority(pthread_self(), params_.solver_thread_priority))
    base::set_time_shared(pthread_self());
  using Clock = std::chrono::steady_clock;
  const auto poll = std::chrono::microseconds(100);
  const auto idle_poll = std::chrono::milliseconds(2);
  const auto doze =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(0.8 * params_.period_s));
  Request req;
  auto last_work = Clock::now();
  while (!stop_.load(std::memory_order_acquire)) {
    if (requests_.fetch(req)) {
      const Clock::time_point posted{std::chrono::nanoseconds(req.posted_ns)};
      if (req.cold) solver_->forget_warm_start();
      SolveOutcome outcome;
      try {
        outcome = solver_->solve(to_solve_request(req));
      } catch (...) {
        outcome.status = SolveStatus::failed;
      }
      record(outcome);
      results_.publish(Result{req.seq, usable(outcome.status), outcome.u0});
      completed_seq_.store(req.seq, std::memory_order_release);
      // The next request comes one period after this one: sleep most of it instead of polling.
      std::this_thread::sleep_until(posted + doze);
      last_work = Clock::now();
      continue;
    }
    // No request: poll every 100 µs while requests are expected, then back off to 2 ms once none came for
    // two periods (not selected, or the loop disarmed), so an idle MPC costs 500 wake-ups/s, not 10,000.
    // A request that finds the worker backed off waits ≤ 2 ms of its 20-ms period.
    const auto idle = Clock::now() - last_work;
    std::this_thread::sleep_for(idle > 2 * doze ? idle_poll : poll);
  }
}

SolveRequest MpcController::to_solve_request(const Request& r) noexcept {
  SolveRequest s;
  s.x0 = Eigen::Vector2d(r.x0[0], r.x0[1]);
  s.target.x = Eigen::Vector2d(r.x_ss[0], r.x_ss[1]);
  s.target.u = r.u_ss;
  s.disturbance = r.disturbance;
  return s;
}

void MpcController::record(const SolveOutcome& o) noexcept {
  wall_us_.record(o.wall_us);
  cpu_us_.record(o.cpu_us);
  status_counts_[static_cast<std::size_t>(o.status)].fetch_add(1, std::memory_order_relaxed);
  if (o.warm) warm_count_.fetch_add(1, std::memory_order_relaxed);
  iteration_sum_.fetch_add(static_cast<std::uint64_t>(std::max(o.iterations, 0)), std::memory_order_relaxed);
  int prev = iteration_max_.load(std::memory_order_relaxed);
  while (o.iterations > prev &&
         !iteration_max_.compare_exchange_weak(prev, o.iterations, std::memory_order_relaxed)) {
  }
  if (o.status == SolveStatus::deadline) {
    prev = deadline_iteration_max_.load(std::memory_order_relaxed);
    while (o.iterations > prev &&
           !deadline_iteration_max_.compare_exchange_weak(prev, o.iterations, std::memory_order_relaxed)) {
    }
  }
}

void MpcController::reset(const ControlInput& input) noexcept {
  const double limit = params_.input_limit;
  const double u_applied =
      std::isfinite(input.applied_voltage) ? std::clamp(input.applied_voltage, -limit, limit) : 0.0;
  startup_u_ = u_applied;
  first_update_ = true;
  cold_next_ = true;
  const double since = input.time_s - track_time_;
  track_time_ = std::numeric_limits<double>::quiet_NaN();
  if (std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s) {
    // Tracked until the previous tick: x̂ (rate and disturbance included) follows the plant, valid at the
    // last grid point G of the tracking. The first update steps the observer from x̂ at this very tick, so
    // bring it here: a whole period → the observer step; part of one → the filtered estimate at G
    // predicted over the voltage applied since. (Taken as valid here while it is valid at G, the estimate
    // is off by the motion since G, and the observer's weakly observable split between pitch and output
    // disturbance turns that into a disturbance of several degrees after a few switches: issue 10, seed
    // 1009.)
    track_voltage_integral_ += u_applied * since;
    const double dt = input.time_s - track_step_time_;
    if (dt >= params_.period_s * (1.0 - 1e-6)) {
      track_grid_step(input);
    } else if (dt > 0.0) {
      const double innovation = track_pitch_ - (x_hat_(0) + x_hat_(2));
      x_hat_ = predict_for(x_hat_ + filter_gain_ * innovation, track_voltage_integral_ / dt, dt);
    }
    if (!x_hat_.allFinite()) x_hat_ << input.pitch_rad, 0.0, 0.0;
    target_ = steady_target(design_, params_, input.reference_rad, x_hat_(2));
    tracked_start_ = true;
    return;
  }
  tracked_start_ = false;
  // The model's equilibrium pitch for the voltage being applied; the disturbance explains the difference to
  // the measurement, so the observer starts at rest in equilibrium and the first target reproduces u_applied.
  double theta_eq = input.pitch_rad;
  if (params_.prediction == MpcModel::linear) {
    theta_eq = u_applied * design_.target_map(0) / design_.target_map(2);
  } else if (std::abs(u_applied / design_.kappa) <= 1.0) {
    theta_eq = std::asin(u_applied / design_.kappa);
  }
  const double d0 = input.pitch_rad - theta_eq;
  x_hat_ << theta_eq, 0.0, d0;
  target_ = steady_target(design_, params_, input.reference_rad, d0);
  has_estimate_ = true;
}

void MpcController::track_grid_step(const ControlInput& input) noexcept {
  const double elapsed = input.time_s - track_step_time_;
  if (!(elapsed >= params_.period_s * (1.0 - 1e-6))) return;
  // The predictor observer of update(): x̂_{G+1|G} from y_G (measured at the grid point) and the voltage
  // held over [G, G+1] — here the mean of what the loop applied, its zero-order-hold equivalent.
  const double u_mean = track_voltage_integral_ / elapsed;
  x_hat_ = observer_step(design_, params_.prediction, x_hat_, u_mean, track_pitch_);
  // A late tick (an overrun) passed the grid point: predict the rest of the way to this tick.
  if (elapsed > params_.period_s * (1.0 + 1e-6))
    x_hat_ = predict_for(x_hat_, u_mean, elapsed - params_.period_s);
  if (!x_hat_.allFinite()) x_hat_ << input.pitch_rad, 0.0, 0.0;
  track_step_time_ = input.time_s;
  track_pitch_ = input.pitch_rad;
  track_voltage_integral_ = 0.0;
}

void MpcController::track(const ControlInput& input) noexcept {
  const double since = input.time_s - track_time_;
  const double u = std::isfinite(input.applied_voltage)
                       ? std::clamp(input.applied_voltage, -params_.input_limit, params_.input_limit)
                       : 0.0;
  if (std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s) {
    // input.applied_voltage is what the loop held over the last tick.
    track_voltage_integral_ += u * since;
    track_grid_step(input);
  } else if (std::isnan(track_time_) && has_estimate_ && input.time_s > time_prev_ &&
             input.time_s - time_prev_ <= 2.0 * params_.period_s) {
    // It ran until now. Its last update stepped the observer to the next grid point assuming its own voltage
    // held until then; take that step again on the grid with the voltage the loop really applies: from
    // x̂_{k|k−1} and y_k at t_k, its output held since t_k (what the loop applied in the previous tick).
    x_hat_ = x_prev_;
    track_step_time_ = time_prev_;
    track_pitch_ = pitch_prev_;
    track_voltage_integral_ = u * (input.time_s - time_prev_);
    track_grid_step(input);
  } else {
    // Start tracking from the bumpless equilibrium (never ran, or too long ago).
    reset(input);
    track_step_time_ = input.time_s;
    track_pitch_ = input.pitch_rad;
    track_voltage_integral_ = 0.0;
  }
  track_time_ = input.time_s;
}

ControlOutput MpcController::update(const ControlInput& input) noexcept {
  ControlOutput out;
  track_time_ = std::numeric_limits<double>::quiet_NaN();  // running: track() continues from this state
  has_estimate_ = true;
  double u = 0.0;
  if (first_update_) {
    // No plan exists yet. From a tracked estimate: the MPC's own law without active bounds (the terminal
    // LQR law, its fallback), which stops a beam that the previous controller left moving; from a bare
    // reset (no estimate worth acting on): hold what is applied (bumpless).
    u = tracked_start_ ? lqr_fallback(design_, params_, x_hat_.head<2>(), target_) : startup_u_;
    first_update_ = false;
  } else {
    Result r;
    if (mode_ == ExecutionMode::virtual_clock) {
      r = inline_result_;
    } else {
      (void)results_.fetch(r);
      if (r.seq != seq_) late_.fetch_add(1, std::memory_order_relaxed);
    }
    if (r.seq == seq_ && r.usable) {
      u = r.u;
    } else {
      // x̂_{k|k−1} and the target are exactly what the missing solve was for.
      u = lqr_fallback(design_, params_, x_hat_.head<2>(), target_);
      fallbacks_.fetch_add(1, std::memory_order_relaxed);
      out.status = UpdateStatus::fallback;
    }
  }
  u = std::clamp(u, -params_.input_limit, params_.input_limit);

  x_prev_ = x_hat_;
  pitch_prev_ = input.pitch_rad;
  time_prev_ = input.time_s;
  x_hat_ = observer_step(design_, params_.prediction, x_hat_, u, input.pitch_rad);
  target_ = steady_target(design_, params_, input.reference_rad, x_hat_(2));

  Request req;
  req.seq = ++seq_;
  req.cold = cold_next_;
  req.x0[0] = x_hat_(0);
  req.x0[1] = x_hat_(1);
  req.x_ss[0] = target_.x(0);
  req.x_ss[1] = target_.x(1);
  req.u_ss = target_.u;
  req.disturbance = x_hat_(2);
  cold_next_ = false;
  if (mode_ == ExecutionMode::virtual_clock) {
    SolveOutcome outcome;
    try {
      if (req.cold) solver_->forget_warm_start();
      SolveRequest r = to_solve_request(req);
      r.cpu_budget = params_.virtual_clock_cpu_budget;
      outcome = solver_->solve(r);
    } catch (...) {
      outcome.status = SolveStatus::failed;
    }
    record(outcome);
    inline_result_ = Result{req.seq, usable(outcome.status), outcome.u0};
  } else {
    // steady_clock reads CLOCK_MONOTONIC through the vDSO: no syscall.
    req.posted_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                        std::chrono::steady_clock::now().time_since_epoch())
                        .count();
    requests_.publish(req);
  }

  out.voltage = u;
  if (!std::isfinite(u) || !x_hat_.allFinite()) out.status = UpdateStatus::fault;
  return out;
}

MpcSolveStats MpcController::solve_stats() const noexcept {
  MpcSolveStats s;
  s.solves = wall_us_.count();
  s.optimal = status_counts_[static_cast<std::size_t>(SolveStatus::optimal)].load(std::memory_order_relaxed);
  s.acceptable =
      status_counts_[static_cast<std::size_t>(SolveStatus::acceptable)].load(std::memory_order_relaxed);
  s.iteration_limit =
      status_counts_[static_cast<std::size_t>(SolveStatus::iteration_limit)].load(std::memory_order_relaxed);
  s.deadline =
      status_counts_[static_cast<std::size_t>(SolveStatus::deadline)].load(std::memory_order_relaxed);
  s.failed = status_counts_[static_cast<std::size_t>(SolveStatus::failed)].load(std::memory_order_relaxed);
  s.warm = warm_count_.load(std::memory_order_relaxed);
  s.late = late_.load(std::memory_order_relaxed);
  s.fallbacks = fallbacks_.load(std::memory_order_relaxed);
  s.iterations = iteration_sum_.load(std::memory_order_relaxed);
  s.max_iterations = iteration_max_.load(std::memory_order_relaxed);
  s.max_deadline_iterations = deadline_iteration_max_.load(std::memory_order_relaxed);
  return s;
}

bool MpcController::wait_for_solver(double timeout_s) const {
  if (mode_ != ExecutionMode::real_time) return true;
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (completed_seq_.load(std::memory_order_acquire) < seq_) {
    if (std::chrono::steady_clock::now() > until) return false;
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  return true;
}

}  // namespace aero2::ctl
