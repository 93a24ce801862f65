// The MPC's optimisation problems in Ipopt's TNLP form. Two formulations of the same problem
// (mpc_design.hpp):
//
//   condensed  variables [u_0 … u_{N−1} | s_θ | s_ω]; the states are eliminated (X = Φx₀ + ΓU), so the
//              Hessian is the dense N×N matrix H and the soft-constraint rows are dense lower-triangular.
//   sparse     variables [u_0, x_1, u_1, x_2, …, u_{N−1}, x_N | s_θ | s_ω]; the dynamics are 2N equality
//   rows,
//              Hessian and Jacobian are banded. With the nonlinear model (NMPC) the dynamics rows carry the
//              sin θ residual and the Hessian gets the exact second derivatives λ·(−b κ sin θ_i).
//
// Soft constraints, when configured, act on the predicted output y_i = θ_i + d (lower and upper row per step,
// one slack s_i ≥ 0 shared by both) and on ω_i; the slacks cost ρ₁ s + ρ₂ s².
//
// Everything that changes from one solve to the next (x₀, target, d) enters the function values only: the
// bounds, the sparsity structure and — for the linear model — the Jacobian and Hessian values are constant,
// so Ipopt is told so (jac_c_constant, jac_d_constant, hessian_constant). The structure is declared once.
//
// Not real-time safe: Ipopt calls these methods from the solving thread (the MPC worker, or the virtual-clock
// loop), and they do not allocate after construction.
#pragma once

#include <IpTNLP.hpp>
#include <chrono>
#include <cstdint>
#include <span>
#include <vector>

#include "aero2/controllers/mpc_design.hpp"
#include "aero2/controllers/mpc_params.hpp"
#include "aero2/controllers/mpc_solve.hpp"

namespace aero2::ctl {

class MpcProblem : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;

  // tail_slacks: the soft constraints are rows with slack variables after the core variables (condensed).
  MpcProblem(const MpcParams& params, const MpcDesign& design, bool tail_slacks);

  void set_request(const SolveRequest& request) {
    request_ = request;
    on_request();
  }
  const SolveRequest& request() const { return request_; }

  // Starting point of the next solve (both are given to Ipopt as a warm start with multipliers):
  //   shifted  the previous solution shifted by one step, primal and dual (when `warm` and it is still
  //   valid); fresh    the saturated LQR rollout pushed into the interior, bound multipliers on the central
  //   path.
  enum class Start : std::uint8_t { shifted, fresh };
  Start prepare_start(bool warm);
  // Forget the previous solution (after a controller reset): the next start is cold.
  void forget_solution() { have_solution_ = false; }

  // The solve stops at the next iteration once the calling thread has used `budget` of CPU time.
  void set_cpu_budget(double budget_s) { cpu_budget_s_ = budget_s; }
  bool budget_exceeded() const { return budget_exceeded_; }
  int iterations() const { return iterations_; }

  Index variables() const { return n_; }
  Index constraints() const { return m_; }
  int horizon() const { return horizon_; }
  bool has_solution() const { return have_solution_; }
  // Of the last finished solve (whatever its status): u_0 … u_{N−1}, x_1 … x_N (2N), slacks.
  virtual void inputs(std::span<double> u) const = 0;
  virtual void states(std::span<double> x) const = 0;
  virtual double max_slack() const;
  // The raw primal solution and its layout, for tests.
  const std::vector<Number>& solution() const { return x_sol_; }
  Index slack_offset() const { return slack_offset_; }

  // Ipopt TNLP interface (the parts common to both formulations).
  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) override;
  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_l, Number* z_u, Index m,
                          bool init_lambda, Number* lambda) override;
  bool intermediate_callback(Ipopt::AlgorithmMode mode, Index iter, Number obj_value, Number inf_pr,
                             Number inf_du, Number mu, Number d_norm, Number regularization_size,
                             Number alpha_du, Number alpha_pr, Index ls_trials,
                             const Ipopt::IpoptData* ip_data,
                             Ipopt::IpoptCalculatedQuantities* ip_cq) override;
  void finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number* z_l,
                         const Number* z_u, Index m, const Number* g, const Number* lambda, Number obj_value,
                         const Ipopt::IpoptData* ip_data, Ipopt::IpoptCalculatedQuantities* ip_cq) override;

 protected:
  // Layout helpers filled by the derived constructors.
  void set_layout(Index n_core, Index m_core);
  virtual void on_request() {}
  // Bounds of the core variables (inputs, states); slacks are [0, ∞).
  virtual void core_variable_bounds(Number* x_l, Number* x_u) const = 0;
  // Constraint-row bounds of the core rows (dynamics); the soft rows are handled here.
  virtual void core_row_bounds(Number* g_l, Number* g_u) const = 0;
  // Shift a primal/dual iterate by one step in place; cold primal start.
  virtual void shift(std::vector<Number>& x, std::vector<Number>& z_l, std::vector<Number>& z_u,
                     std::vector<Number>& lambda) const = 0;
  virtual void cold_start(std::vector<Number>& x) const = 0;
  void shift_slacks(std::vector<Number>& v, Index offset) const;
  void shift_soft_rows(std::vector<Number>& lambda) const;

  // Slack cost and its derivatives (shared).
  Number slack_objective(const Number* x) const;
  void slack_gradient(const Number* x, Number* grad) const;

  const MpcParams& params_;
  const MpcDesign& design_;
  int horizon_ = 0;
  Index n_ = 0;             // variables
  Index m_ = 0;             // rows
  Index slack_offset_ = 0;  // first slack variable
  Index soft_row_offset_ = 0;
  int pitch_slacks_ = 0;  // N when the pitch range is on, else 0
  int rate_slacks_ = 0;   // N when the rate limit is on, else 0
  SolveRequest request_;

  std::vector<Number> x_start_, zl_start_, zu_start_, lambda_start_;
  std::vector<Number> x_sol_, zl_sol_, zu_sol_, lambda_sol_;
  std::vector<Number> xl_, xu_, gl_, gu_;  // bounds, for the fresh start
  bool have_solution_ = false;             // the last solve converged: its iterate may seed a warm start
  double solved_target_u_ = 0.0;           // the steady-state input the last solution was computed for
  double cpu_budget_s_ = 1e9;
  double cpu_start_s_ = 0.0;
  bool budget_exceeded_ = false;
  int iterations_ = 0;
};

// Thread CPU time in seconds (CLOCK_THREAD_CPUTIME_ID: one syscall, so never on the RT thread).
double thread_cpu_seconds() noexcept;

class CondensedMpcProblem final : public MpcProblem {
 public:
  CondensedMpcProblem(const MpcParams& params, const MpcDesign& design);

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override;
  bool eval_f(Index n, const Number* x, bool new_x, Number& obj_value) override;
  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* grad_f) override;
  bool eval_g(Index n, const Number* x, bool new_x, Index m, Number* g) override;
  bool eval_jac_g(Index n, const Number* x, bool new_x, Index m, Index nele_jac, Index* i_row, Index* j_col,
                  Number* values) override;
  bool eval_h(Index n, const Number* x, bool new_x, Number obj_factor, Index m, const Number* lambda,
              bool new_lambda, Index nele_hess, Index* i_row, Index* j_col, Number* values) override;
  void inputs(std::span<double> u) const override;
  void states(std::span<double> x) const override;

 private:
  void on_request() override;
  void core_variable_bounds(Number* x_l, Number* x_u) const override;
  void core_row_bounds(Number* g_l, Number* g_u) const override;
  void shift(std::vector<Number>& x, std::vector<Number>& z_l, std::vector<Number>& z_u,
             std::vector<Number>& lambda) const override;
  void cold_start(std::vector<Number>& x) const override;

  Eigen::VectorXd g_lin_;          // linear term of ½U'HU + gᵀU for the current request
  Eigen::VectorXd free_response_;  // Φ x₀ (2N)
  Index nnz_jac_ = 0;
  Index nnz_h_ = 0;
};

class SparseMpcProblem final : public MpcProblem {
 public:
  SparseMpcProblem(const MpcParams& params, const MpcDesign& design);

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override;
  bool eval_f(Index n, const Number* x, bool new_x, Number& obj_value) override;
  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* grad_f) override;
  bool eval_g(Index n, const Number* x, bool new_x, Index m, Number* g) override;
  bool eval_jac_g(Index n, const Number* x, bool new_x, Index m, Index nele_jac, Index* i_row, Index* j_col,
                  Number* values) override;
  bool eval_h(Index n, const Number* x, bool new_x, Number obj_factor, Index m, const Number* lambda,
              bool new_lambda, Index nele_hess, Index* i_row, Index* j_col, Number* values) override;
  void inputs(std::span<double> u) const override;
  void states(std::span<double> x) const override;
  double max_slack() const override;

  // Layout, for tests: variables per stage and the index of u_i.
  Index stride() const { return stride_; }
  Index u_index(int i) const { return stride_ * i; }

 private:
  // θ_j or ω_j as a signed sum of variables (the slot, plus the slacks when constrained).
  struct Term {
    Index index;
    double coef;
    int kind;  // 0: θ, 1: ω
  };
  void core_variable_bounds(Number* x_l, Number* x_u) const override;
  void core_row_bounds(Number* g_l, Number* g_u) const override;
  void shift(std::vector<Number>& x, std::vector<Number>& z_l, std::vector<Number>& z_u,
             std::vector<Number>& lambda) const override;
  void cold_start(std::vector<Number>& x) const override;
  Index base(int j) const { return stride_ * (j - 1); }  // stage j = 1 … N: [u_{j−1}, θ-slot, ω-slot, slacks]
  int state_terms(int j, Term* terms) const;             // θ terms first, then ω terms; at most 6
  Eigen::Vector2d state_value(const Number* x, int j) const;  // [θ_j, ω_j]; j = 0 is x₀
  void set_state(std::vector<Number>& x, int j, const Eigen::Vector2d& state) const;
  bool is_slack(Index i) const;

  bool nonlinear_ = false;
  Index stride_ = 3;
  Index off_p_ = 0;          // offset of p_j within a stage (0: no pitch range)
  Index off_a_ = 0;          // offset of a_j within a stage (0: no rate limit)
  double slack_unit_ = 1.0;  // a slack variable of 1 is slack_unit_ rad (rad/s): s' = ρ₁ s
  Index nnz_jac_ = 0;
  Index nnz_h_ = 0;
};

}  // namespace aero2::ctl
