#include "mpc_problem.hpp"

#include <time.h>

#include <algorithm>
#include <cmath>

namespace aero2::ctl {

namespace {

// Ipopt treats |bound| ≥ nlp_upper_bound_inf (1e19) as absent.
constexpr double kInf = 2e19;

}  // namespace

double thread_cpu_seconds() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// ---------------------------------------------------------------------------------------------------------------
// Common part: layout, soft constraints, starting point, deadline, solution storage.

MpcProblem::MpcProblem(const MpcParams& params, const MpcDesign& design, bool tail_slacks)
    : params_(params), design_(design), horizon_(params.horizon) {
  pitch_slacks_ = tail_slacks && params.pitch_constrained ? horizon_ : 0;
  rate_slacks_ = tail_slacks && params.rate_constrained ? horizon_ : 0;
}

void MpcProblem::set_layout(Index n_core, Index m_core) {
  slack_offset_ = n_core;
  soft_row_offset_ = m_core;
  n_ = n_core + pitch_slacks_ + rate_slacks_;
  m_ = m_core + 2 * (pitch_slacks_ + rate_slacks_);
  const auto n = static_cast<std::size_t>(n_);
  const auto m = static_cast<std::size_t>(m_);
  x_start_.assign(n, 0.0);
  zl_start_.assign(n, 0.0);
  zu_start_.assign(n, 0.0);
  lambda_start_.assign(m, 0.0);
  x_sol_.assign(n, 0.0);
  zl_sol_.assign(n, 0.0);
  zu_sol_.assign(n, 0.0);
  lambda_sol_.assign(m, 0.0);
  xl_.assign(n, 0.0);
  xu_.assign(n, 0.0);
  gl_.assign(m, 0.0);
  gu_.assign(m, 0.0);
}

bool MpcProblem::get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) {
  if (n != n_ || m != m_) return false;
  core_variable_bounds(x_l, x_u);
  for (Index i = slack_offset_; i < n_; ++i) {
    x_l[i] = 0.0;
    x_u[i] = kInf;
  }
  core_row_bounds(g_l, g_u);
  // Soft rows: lower row  y_j + s_j ≥ lo,  upper row  y_j − s_j ≤ hi.
  Index row = soft_row_offset_;
  for (int j = 0; j < pitch_slacks_; ++j, row += 2) {
    g_l[row] = params_.pitch_min_rad;
    g_u[row] = kInf;
    g_l[row + 1] = -kInf;
    g_u[row + 1] = params_.pitch_max_rad;
  }
  for (int j = 0; j < rate_slacks_; ++j, row += 2) {
    g_l[row] = -params_.rate_limit_rad_s;
    g_u[row] = kInf;
    g_l[row + 1] = -kInf;
    g_u[row + 1] = params_.rate_limit_rad_s;
  }
  return true;
}

MpcProblem::Start MpcProblem::prepare_start(bool warm) {
  budget_exceeded_ = false;
  iterations_ = 0;
  cpu_start_s_ = thread_cpu_seconds();
  // A reference step moves the whole optimum (and typically the active set): an interior-point method
  // restarted from the old solution with a small barrier parameter then needs more iterations than a fresh
  // start from the saturated LQR rollout (measured at the profile's ±40° steps, docs/mpc.md).
  const bool target_moved = std::abs(request_.target.u - solved_target_u_) > params_.restart_target_change_v;
  if (warm && have_solution_ && !target_moved) {
    x_start_ = x_sol_;
    zl_start_ = zl_sol_;
    zu_start_ = zu_sol_;
    lambda_start_ = lambda_sol_;
    shift(x_start_, zl_start_, zu_start_, lambda_start_);
    shift_slacks(x_start_, slack_offset_);
    shift_slacks(zl_start_, slack_offset_);
    shift_slacks(zu_start_, slack_offset_);
    shift_soft_rows(lambda_start_);
    return Start::shifted;
  }
  // Fresh start: the saturated LQR rollout, moved into the interior like Ipopt's own bound_push/bound_frac,
  // with bound multipliers on the central path z·s = μ₀ (μ₀ = 0.01). Measured: fewer iterations than
  // Ipopt's default initialisation from the same point (docs/mpc.md).
  std::fill(x_start_.begin(), x_start_.end(), 0.0);
  cold_start(x_start_);
  get_bounds_info(n_, xl_.data(), xu_.data(), m_, gl_.data(), gu_.data());
  constexpr double kMu0 = 1e-2;
  for (std::size_t i = 0; i < x_start_.size(); ++i) {
    const double lo = xl_[i];
    const double hi = xu_[i];
    const bool has_lo = lo > -1e19;
    const bool has_hi = hi < 1e19;
    double push = 1e-2 * std::max(1.0, std::max(has_lo ? std::abs(lo) : 0.0, has_hi ? std::abs(hi) : 0.0));
    if (has_lo && has_hi) push = std::min(push, 1e-2 * (hi - lo));
    double& x = x_start_[i];
    if (has_lo) x = std::max(x, lo + push);
    if (has_hi) x = std::min(x, hi - push);
    zl_start_[i] = has_lo ? kMu0 / (x - lo) : 0.0;
    zu_start_[i] = has_hi ? kMu0 / (hi - x) : 0.0;
  }
  std::fill(lambda_start_.begin(), lambda_start_.end(), 0.0);
  return Start::fresh;
}

void MpcProblem::shift_slacks(std::vector<Number>& v, Index offset) const {
  auto shift_block = [&](Index first, int count) {
    if (count <= 0) return;
    for (int j = 0; j + 1 < count; ++j)
      v[static_cast<std::size_t>(first + j)] = v[static_cast<std::size_t>(first + j + 1)];
  };
  shift_block(offset, pitch_slacks_);
  shift_block(offset + pitch_slacks_, rate_slacks_);
}

void MpcProblem::shift_soft_rows(std::vector<Number>& lambda) const {
  auto shift_block = [&](Index first, int steps) {
    for (int j = 0; j + 1 < steps; ++j) {
      lambda[static_cast<std::size_t>(first + 2 * j)] = lambda[static_cast<std::size_t>(first + 2 * j + 2)];
      lambda[static_cast<std::size_t>(first + 2 * j + 1)] =
          lambda[static_cast<std::size_t>(first + 2 * j + 3)];
    }
  };
  shift_block(soft_row_offset_, pitch_slacks_);
  shift_block(soft_row_offset_ + 2 * pitch_slacks_, rate_slacks_);
}

bool MpcProblem::get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_l, Number* z_u,
                                    Index m, bool init_lambda, Number* lambda) {
  if (n != n_ || m != m_) return false;
  if (init_x) std::copy(x_start_.begin(), x_start_.end(), x);
  if (init_z) {
    std::copy(zl_start_.begin(), zl_start_.end(), z_l);
    std::copy(zu_start_.begin(), zu_start_.end(), z_u);
  }
  if (init_lambda) std::copy(lambda_start_.begin(), lambda_start_.end(), lambda);
  return true;
}

bool MpcProblem::intermediate_callback(Ipopt::AlgorithmMode /*mode*/, Index iter, Number /*obj_value*/,
                                       Number /*inf_pr*/, Number /*inf_du*/, Number /*mu*/, Number /*d_norm*/,
                                       Number /*regularization_size*/, Number /*alpha_du*/,
                                       Number /*alpha_pr*/, Index /*ls_trials*/,
                                       const Ipopt::IpoptData* /*ip_data*/,
                                       Ipopt::IpoptCalculatedQuantities* /*ip_cq*/) {
  iterations_ = iter;
  if (thread_cpu_seconds() - cpu_start_s_ > cpu_budget_s_) {
    budget_exceeded_ = true;
    return false;  // Ipopt stops with User_Requested_Stop
  }
  return true;
}

void MpcProblem::finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number* z_l,
                                   const Number* z_u, Index m, const Number* /*g*/, const Number* lambda,
                                   Number /*obj_value*/, const Ipopt::IpoptData* /*ip_data*/,
                                   Ipopt::IpoptCalculatedQuantities* /*ip_cq*/) {
  if (n != n_ || m != m_ || x == nullptr) {
    have_solution_ = false;
    return;
  }
  std::copy(x, x + n, x_sol_.begin());
  if (z_l != nullptr) std::copy(z_l, z_l + n, zl_sol_.begin());
  if (z_u != nullptr) std::copy(z_u, z_u + n, zu_sol_.begin());
  if (lambda != nullptr) std::copy(lambda, lambda + m, lambda_sol_.begin());
  have_solution_ = status == Ipopt::SUCCESS || status == Ipopt::STOP_AT_ACCEPTABLE_POINT;
  solved_target_u_ = request_.target.u;
}

double MpcProblem::max_slack() const {
  double s = 0.0;
  for (Index i = slack_offset_; i < n_; ++i) s = std::max(s, x_sol_[static_cast<std::size_t>(i)]);
  return s;
}

MpcProblem::Number MpcProblem::slack_objective(const Number* x) const {
  Number f = 0.0;
  for (Index i = slack_offset_; i < n_; ++i)
    f += params_.slack_linear * x[i] + params_.slack_quadratic * x[i] * x[i];
  return f;
}

void MpcProblem::slack_gradient(const Number* x, Number* grad) const {
  for (Index i = slack_offset_; i < n_; ++i)
    grad[i] = params_.slack_linear + 2.0 * params_.slack_quadratic * x[i];
}

// ---------------------------------------------------------------------------------------------------------------
// Condensed: variables [U | slacks], rows [soft rows].

CondensedMpcProblem::CondensedMpcProblem(const MpcParams& params, const MpcDesign& design)
    : MpcProblem(params, design, /*tail_slacks=*/true) {
  const Index n = horizon_;
  set_layout(n, 0);
  g_lin_ = Eigen::VectorXd::Zero(n);
  free_response_ = Eigen::VectorXd::Zero(2 * static_cast<Eigen::Index>(n));
  // Each soft row j (1-based) holds Γ's first j entries of its state row and its slack.
  const Index per_type = 2 * (n * (n + 1) / 2 + n);
  nnz_jac_ = (pitch_slacks_ > 0 ? per_type : 0) + (rate_slacks_ > 0 ? per_type : 0);
  nnz_h_ = n * (n + 1) / 2 + pitch_slacks_ + rate_slacks_;
}

bool CondensedMpcProblem::get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                                       IndexStyleEnum& index_style) {
  n = n_;
  m = m_;
  nnz_jac_g = nnz_jac_;
  nnz_h_lag = nnz_h_;
  index_style = C_STYLE;
  return true;
}

void CondensedMpcProblem::on_request() {
  const SolveRequest& q = request_;
  g_lin_.noalias() = design_.grad_x0 * q.x0;
  g_lin_.noalias() += design_.grad_xss * q.target.x;
  g_lin_.array() += design_.grad_uss * q.target.u;
  free_response_.noalias() = design_.phi * q.x0;
}

void CondensedMpcProblem::core_variable_bounds(Number* x_l, Number* x_u) const {
  for (int i = 0; i < horizon_; ++i) {
    x_l[i] = -params_.input_limit;
    x_u[i] = params_.input_limit;
  }
}

void CondensedMpcProblem::core_row_bounds(Number* /*g_l*/, Number* /*g_u*/) const {}

bool CondensedMpcProblem::eval_f(Index n, const Number* x, bool /*new_x*/, Number& obj_value) {
  const Eigen::Map<const Eigen::VectorXd> u(x, horizon_);
  // ½UᵀHU through the lower triangle only (H is symmetric): no temporaries.
  double quad = 0.0;
  for (int j = 0; j < horizon_; ++j) {
    double col = 0.5 * design_.hessian(j, j) * u(j);
    for (int i = j + 1; i < horizon_; ++i) col += design_.hessian(i, j) * u(i);
    quad += u(j) * col;
  }
  obj_value = quad + g_lin_.dot(u) + slack_objective(x);
  return n == n_;
}

bool CondensedMpcProblem::eval_grad_f(Index n, const Number* x, bool /*new_x*/, Number* grad_f) {
  const Eigen::Map<const Eigen::VectorXd> u(x, horizon_);
  Eigen::Map<Eigen::VectorXd> g(grad_f, horizon_);
  g.noalias() = design_.hessian * u;
  g += g_lin_;
  slack_gradient(x, grad_f);
  return n == n_;
}

bool CondensedMpcProblem::eval_g(Index n, const Number* x, bool /*new_x*/, Index m, Number* g) {
  if (n != n_ || m != m_) return false;
  const double d = request_.disturbance;
  auto rows = [&](Index row, int state, int slack_first, double offset) {
    for (int j = 1; j <= horizon_; ++j, row += 2) {
      const Index sr = 2 * (j - 1) + state;  // row of Γ / Φx₀ for this state at step j
      double v = free_response_(sr) + offset;
      for (int i = 0; i < j; ++i) v += design_.gamma(sr, i) * x[i];
      const double s = x[slack_first + j - 1];
      g[row] = v + s;
      g[row + 1] = v - s;
    }
    return row;
  };
  Index row = soft_row_offset_;
  if (pitch_slacks_ > 0) row = rows(row, 0, static_cast<int>(slack_offset_), d);
  if (rate_slacks_ > 0) rows(row, 1, static_cast<int>(slack_offset_) + pitch_slacks_, 0.0);
  return true;
}

bool CondensedMpcProblem::eval_jac_g(Index n, const Number* /*x*/, bool /*new_x*/, Index m, Index nele_jac,
                                     Index* i_row, Index* j_col, Number* values) {
  if (n != n_ || m != m_ || nele_jac != nnz_jac_) return false;
  Index k = 0;
  Index row = soft_row_offset_;
  auto rows = [&](int state, int slack_first) {
    for (int j = 1; j <= horizon_; ++j, row += 2) {
      const Index sr = 2 * (j - 1) + state;
      for (int side = 0; side < 2; ++side) {
        for (int i = 0; i < j; ++i, ++k) {
          if (values == nullptr) {
            i_row[k] = row + side;
            j_col[k] = i;
          } else {
            values[k] = design_.gamma(sr, i);
          }
        }
        if (values == nullptr) {
          i_row[k] = row + side;
          j_col[k] = slack_first + j - 1;
        } else {
          values[k] = side == 0 ? 1.0 : -1.0;
        }
        ++k;
      }
    }
  };
  if (pitch_slacks_ > 0) rows(0, static_cast<int>(slack_offset_));
  if (rate_slacks_ > 0) rows(1, static_cast<int>(slack_offset_) + pitch_slacks_);
  return k == nnz_jac_;
}

bool CondensedMpcProblem::eval_h(Index n, const Number* /*x*/, bool /*new_x*/, Number obj_factor, Index m,
                                 const Number* /*lambda*/, bool /*new_lambda*/, Index nele_hess, Index* i_row,
                                 Index* j_col, Number* values) {
  if (n != n_ || m != m_ || nele_hess != nnz_h_) return false;
  Index k = 0;
  for (int i = 0; i < horizon_; ++i) {
    for (int j = 0; j <= i; ++j, ++k) {
      if (values == nullptr) {
        i_row[k] = i;
        j_col[k] = j;
      } else {
        values[k] = obj_factor * design_.hessian(i, j);
      }
    }
  }
  for (Index s = slack_offset_; s < n_; ++s, ++k) {
    if (values == nullptr) {
      i_row[k] = s;
      j_col[k] = s;
    } else {
      values[k] = obj_factor * 2.0 * params_.slack_quadratic;
    }
  }
  return k == nnz_h_;
}

void CondensedMpcProblem::shift(std::vector<Number>& x, std::vector<Number>& z_l, std::vector<Number>& z_u,
                                std::vector<Number>& /*lambda*/) const {
  for (int i = 0; i + 1 < horizon_; ++i) {
    const auto a = static_cast<std::size_t>(i);
    x[a] = x[a + 1];
    z_l[a] = z_l[a + 1];
    z_u[a] = z_u[a + 1];
  }
}

void CondensedMpcProblem::cold_start(std::vector<Number>& x) const {
  Eigen::Vector2d state = request_.x0;
  for (int i = 0; i < horizon_; ++i) {
    const double u = lqr_fallback(design_, params_, state, request_.target);
    x[static_cast<std::size_t>(i)] = u;
    state = predict_state(design_, MpcModel::linear, state, u);
  }
}

void CondensedMpcProblem::inputs(std::span<double> u) const {
  for (int i = 0; i < horizon_ && i < static_cast<int>(u.size()); ++i)
    u[static_cast<std::size_t>(i)] = x_sol_[static_cast<std::size_t>(i)];
}

void CondensedMpcProblem::states(std::span<double> x) const {
  const Eigen::Map<const Eigen::VectorXd> u(x_sol_.data(), horizon_);
  const Eigen::VectorXd traj = design_.phi * request_.x0 + design_.gamma * u;
  for (Eigen::Index i = 0; i < traj.size() && i < static_cast<Eigen::Index>(x.size()); ++i)
    x[static_cast<std::size_t>(i)] = traj(i);
}

// ---------------------------------------------------------------------------------------------------------------
// Sparse: stage j = 1 … N holds [u_{j−1}, θ-slot, ω-slot, (p_j, q_j), (a_j, b_j)]; rows are the dynamics
// (2N).
//
// Soft constraints are variable bounds, not rows: with the pitch range on, θ_j = y_j + p_j − q_j − d where
// the output y_j ∈ [lo, hi] is the θ-slot and p_j, q_j ≥ 0 are the slacks; with the rate limit on, ω_j = w_j
// + a_j − b_j, w_j ∈ [−limit, limit]. Bounds only add diagonal terms to Ipopt's KKT system, while rows would
// add a row and a slack each (measured: rows made a constrained solve 4–6 ms, docs/mpc.md).

SparseMpcProblem::SparseMpcProblem(const MpcParams& params, const MpcDesign& design)
    : MpcProblem(params, design, /*tail_slacks=*/false),
      nonlinear_(params.prediction == MpcModel::nonlinear) {
  const bool pitch = params.pitch_constrained;
  const bool rate = params.rate_constrained;
  stride_ = 3;
  if (pitch) {
    off_p_ = stride_;
    stride_ += 2;
  }
  if (rate) {
    off_a_ = stride_;
    stride_ += 2;
  }
  // The slacks are in units of cost (s' = ρ₁ s): their bound multipliers are then O(1) instead of O(ρ₁),
  // which the interior-point method's complementarity tolerance handles in fewer iterations (docs/mpc.md).
  slack_unit_ = 1.0 / params.slack_linear;
  const Index n = horizon_;
  set_layout(stride_ * n, 2 * n);
  const Index n_theta = pitch ? 3 : 1;
  const Index n_omega = rate ? 3 : 1;
  nnz_jac_ = n * (n_theta + 1 + n_omega + 1) + (n - 1) * 2 * (n_theta + n_omega);
  const Index t = n_theta + n_omega;
  nnz_h_ = n * (1 + t * (t + 1) / 2);
}

int SparseMpcProblem::state_terms(int j, Term* terms) const {
  const Index b = base(j);
  int k = 0;
  terms[k++] = Term{b + 1, 1.0, 0};
  if (off_p_ > 0) {
    terms[k++] = Term{b + off_p_, slack_unit_, 0};
    terms[k++] = Term{b + off_p_ + 1, -slack_unit_, 0};
  }
  terms[k++] = Term{b + 2, 1.0, 1};
  if (off_a_ > 0) {
    terms[k++] = Term{b + off_a_, slack_unit_, 1};
    terms[k++] = Term{b + off_a_ + 1, -slack_unit_, 1};
  }
  return k;
}

Eigen::Vector2d SparseMpcProblem::state_value(const Number* x, int j) const {
  if (j == 0) return request_.x0;
  Term terms[6];
  const int n = state_terms(j, terms);
  Eigen::Vector2d v(off_p_ > 0 ? -request_.disturbance : 0.0, 0.0);
  for (int k = 0; k < n; ++k) v(terms[k].kind) += terms[k].coef * x[terms[k].index];
  return v;
}

void SparseMpcProblem::set_state(std::vector<Number>& x, int j, const Eigen::Vector2d& state) const {
  const auto b = static_cast<std::size_t>(base(j));
  if (off_p_ > 0) {
    const double y = state(0) + request_.disturbance;
    x[b + 1] = std::clamp(y, params_.pitch_min_rad, params_.pitch_max_rad);
    x[b + static_cast<std::size_t>(off_p_)] = std::max(0.0, y - params_.pitch_max_rad) / slack_unit_;
    x[b + static_cast<std::size_t>(off_p_) + 1] = std::max(0.0, params_.pitch_min_rad - y) / slack_unit_;
  } else {
    x[b + 1] = state(0);
  }
  if (off_a_ > 0) {
    const double w = state(1);
    x[b + 2] = std::clamp(w, -params_.rate_limit_rad_s, params_.rate_limit_rad_s);
    x[b + static_cast<std::size_t>(off_a_)] = std::max(0.0, w - params_.rate_limit_rad_s) / slack_unit_;
    x[b + static_cast<std::size_t>(off_a_) + 1] = std::max(0.0, -params_.rate_limit_rad_s - w) / slack_unit_;
  } else {
    x[b + 2] = state(1);
  }
}

bool SparseMpcProblem::is_slack(Index i) const {
  const Index o = i % stride_;
  return (off_p_ > 0 && (o == off_p_ || o == off_p_ + 1)) || (off_a_ > 0 && (o == off_a_ || o == off_a_ + 1));
}

bool SparseMpcProblem::get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                                    IndexStyleEnum& index_style) {
  n = n_;
  m = m_;
  nnz_jac_g = nnz_jac_;
  nnz_h_lag = nnz_h_;
  index_style = C_STYLE;
  return true;
}

void SparseMpcProblem::core_variable_bounds(Number* x_l, Number* x_u) const {
  for (int j = 1; j <= horizon_; ++j) {
    const Index b = base(j);
    x_l[b] = -params_.input_limit;
    x_u[b] = params_.input_limit;
    x_l[b + 1] = off_p_ > 0 ? params_.pitch_min_rad : -kInf;
    x_u[b + 1] = off_p_ > 0 ? params_.pitch_max_rad : kInf;
    x_l[b + 2] = off_a_ > 0 ? -params_.rate_limit_rad_s : -kInf;
    x_u[b + 2] = off_a_ > 0 ? params_.rate_limit_rad_s : kInf;
    for (Index o = 3; o < stride_; ++o) {
      x_l[b + o] = 0.0;
      x_u[b + o] = kInf;
    }
  }
}

void SparseMpcProblem::core_row_bounds(Number* g_l, Number* g_u) const {
  for (Index r = 0; r < 2 * horizon_; ++r) {
    g_l[r] = 0.0;
    g_u[r] = 0.0;
  }
}

bool SparseMpcProblem::eval_f(Index n, const Number* x, bool /*new_x*/, Number& obj_value) {
  const SteadyTarget& t = request_.target;
  double f = 0.0;
  for (int j = 1; j <= horizon_; ++j) {
    const Eigen::Matrix2d& w = j < horizon_ ? design_.q : design_.p;
    const Eigen::Vector2d e = state_value(x, j) - t.x;
    f += e.dot(w * e);
    const double du = x[u_index(j - 1)] - t.u;
    f += design_.r * du * du;
  }
  const double quad = params_.slack_quadratic * slack_unit_ * slack_unit_;
  for (Index i = 0; i < n_; ++i) {
    if (is_slack(i)) f += x[i] + quad * x[i] * x[i];
  }
  obj_value = f;
  return n == n_;
}

bool SparseMpcProblem::eval_grad_f(Index n, const Number* x, bool /*new_x*/, Number* grad_f) {
  const SteadyTarget& t = request_.target;
  Term terms[6];
  for (int j = 1; j <= horizon_; ++j) {
    const Eigen::Matrix2d& w = j < horizon_ ? design_.q : design_.p;
    const Eigen::Vector2d g = 2.0 * (w * (state_value(x, j) - t.x));
    const int k = state_terms(j, terms);
    for (int i = 0; i < k; ++i) grad_f[terms[i].index] = terms[i].coef * g(terms[i].kind);
    grad_f[u_index(j - 1)] = 2.0 * design_.r * (x[u_index(j - 1)] - t.u);
  }
  const double quad = params_.slack_quadratic * slack_unit_ * slack_unit_;
  for (Index i = 0; i < n_; ++i) {
    if (is_slack(i)) grad_f[i] += 1.0 + 2.0 * quad * x[i];
  }
  return n == n_;
}

bool SparseMpcProblem::eval_g(Index n, const Number* x, bool /*new_x*/, Index m, Number* g) {
  if (n != n_ || m != m_) return false;
  const Eigen::Matrix2d& a = design_.a;
  const Eigen::Vector2d& b = design_.b;
  for (int i = 0; i < horizon_; ++i) {
    const Eigen::Vector2d xi = state_value(x, i);
    const Eigen::Vector2d next = state_value(x, i + 1);
    double v = x[u_index(i)];
    if (nonlinear_) v += design_.kappa * (xi(0) - std::sin(xi(0)));
    const Eigen::Vector2d residual = next - (a * xi + b * v);
    const std::ptrdiff_t row = 2 * static_cast<std::ptrdiff_t>(i);
    g[row] = residual(0);
    g[row + 1] = residual(1);
  }
  return true;
}

bool SparseMpcProblem::eval_jac_g(Index n, const Number* x, bool /*new_x*/, Index m, Index nele_jac,
                                  Index* i_row, Index* j_col, Number* values) {
  if (n != n_ || m != m_ || nele_jac != nnz_jac_) return false;
  const Eigen::Matrix2d& a = design_.a;
  const Eigen::Vector2d& b = design_.b;
  Index k = 0;
  auto put = [&](Index r, Index c, double v) {
    if (values == nullptr) {
      i_row[k] = r;
      j_col[k] = c;
    } else {
      values[k] = v;
    }
    ++k;
  };
  Term next_terms[6];
  Term terms[6];
  for (int i = 0; i < horizon_; ++i) {
    // ∂/∂θ_i of −b (u + κ (θ − sin θ)) is −b κ (1 − cos θ_i).
    double dgamma = 0.0;
    if (nonlinear_ && i > 0 && x != nullptr) dgamma = design_.kappa * (1.0 - std::cos(state_value(x, i)(0)));
    const int nn = state_terms(i + 1, next_terms);
    const int nc = i > 0 ? state_terms(i, terms) : 0;
    for (int row = 0; row < 2; ++row) {
      const Index r = 2 * i + row;
      for (int t = 0; t < nn; ++t) {
        if (next_terms[t].kind == row) put(r, next_terms[t].index, next_terms[t].coef);
      }
      put(r, u_index(i), -b(row));
      for (int t = 0; t < nc; ++t) {
        const double d_state = terms[t].kind == 0 ? -a(row, 0) - b(row) * dgamma : -a(row, 1);
        put(r, terms[t].index, d_state * terms[t].coef);
      }
    }
  }
  return k == nnz_jac_;
}

bool SparseMpcProblem::eval_h(Index n, const Number* x, bool /*new_x*/, Number obj_factor, Index m,
                              const Number* lambda, bool /*new_lambda*/, Index nele_hess, Index* i_row,
                              Index* j_col, Number* values) {
  if (n != n_ || m != m_ || nele_hess != nnz_h_) return false;
  Index k = 0;
  auto put = [&](Index r, Index c, double v) {
    if (values == nullptr) {
      i_row[k] = std::max(r, c);
      j_col[k] = std::min(r, c);
    } else {
      values[k] = v;
    }
    ++k;
  };
  const Eigen::Vector2d& b = design_.b;
  Term terms[6];
  for (int j = 1; j <= horizon_; ++j) {
    const Eigen::Matrix2d& w = j < horizon_ ? design_.q : design_.p;
    put(u_index(j - 1), u_index(j - 1), obj_factor * 2.0 * design_.r);
    double curvature = 0.0;
    if (nonlinear_ && j < horizon_ && values != nullptr && x != nullptr && lambda != nullptr) {
      // θ_j drives rows 2j, 2j+1 through −b κ (θ − sin θ): second derivative −b κ sin θ_j.
      const double s = design_.kappa * std::sin(state_value(x, j)(0));
      const std::ptrdiff_t row = 2 * static_cast<std::ptrdiff_t>(j);
      curvature = -(lambda[row] * b(0) + lambda[row + 1] * b(1)) * s;
    }
    const int nt = state_terms(j, terms);
    for (int p = 0; p < nt; ++p) {
      for (int q = 0; q <= p; ++q) {
        double v = 0.0;
        if (values != nullptr) {
          v = obj_factor * 2.0 * w(terms[p].kind, terms[q].kind) * terms[p].coef * terms[q].coef;
          if (terms[p].kind == 0 && terms[q].kind == 0) v += curvature * terms[p].coef * terms[q].coef;
          if (p == q && is_slack(terms[p].index)) {
            v += obj_factor * 2.0 * params_.slack_quadratic * slack_unit_ * slack_unit_;
          }
        }
        put(terms[p].index, terms[q].index, v);
      }
    }
  }
  return k == nnz_h_;
}

void SparseMpcProblem::shift(std::vector<Number>& x, std::vector<Number>& z_l, std::vector<Number>& z_u,
                             std::vector<Number>& lambda) const {
  const auto core = static_cast<std::size_t>(stride_ * horizon_);
  const auto stride = static_cast<std::size_t>(stride_);
  for (std::size_t i = 0; i + stride < core; ++i) {
    x[i] = x[i + stride];
    z_l[i] = z_l[i + stride];
    z_u[i] = z_u[i + stride];
  }
  // The last stage repeats the last input and predicts one more state with it.
  if (horizon_ >= 2) {
    const Eigen::Vector2d prev = state_value(x.data(), horizon_ - 1);
    const Eigen::Vector2d next =
        predict_state(design_, params_.prediction, prev, x[static_cast<std::size_t>(u_index(horizon_ - 1))]);
    set_state(x, horizon_, next);
  }
  const auto rows = static_cast<std::size_t>(2 * horizon_);
  for (std::size_t r = 0; r + 2 < rows; ++r) lambda[r] = lambda[r + 2];
}

void SparseMpcProblem::cold_start(std::vector<Number>& x) const {
  Eigen::Vector2d state = request_.x0;
  for (int i = 0; i < horizon_; ++i) {
    const double u = lqr_fallback(design_, params_, state, request_.target);
    state = predict_state(design_, params_.prediction, state, u);
    x[static_cast<std::size_t>(u_index(i))] = u;
    set_state(x, i + 1, state);
  }
}

void SparseMpcProblem::inputs(std::span<double> u) const {
  for (int i = 0; i < horizon_ && i < static_cast<int>(u.size()); ++i) {
    u[static_cast<std::size_t>(i)] = x_sol_[static_cast<std::size_t>(u_index(i))];
  }
}

void SparseMpcProblem::states(std::span<double> x) const {
  for (int j = 1; j <= horizon_ && 2 * j <= static_cast<int>(x.size()); ++j) {
    const Eigen::Vector2d v = state_value(x_sol_.data(), j);
    x[static_cast<std::size_t>(2 * (j - 1))] = v(0);
    x[static_cast<std::size_t>(2 * (j - 1) + 1)] = v(1);
  }
}

double SparseMpcProblem::max_slack() const {
  double s = 0.0;
  for (Index i = 0; i < n_; ++i) {
    if (is_slack(i)) s = std::max(s, x_sol_[static_cast<std::size_t>(i)] * slack_unit_);
  }
  return s;
}

}  // namespace aero2::ctl
