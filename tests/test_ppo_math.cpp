// The trainer's PPO pieces against independent computations: finite differences, closed forms and
// hand-computed values (Stable-Baselines3's PPO; docs/ppo.md).
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <vector>

#include "aero2/train/mlp.hpp"
#include "aero2/train/ppo_math.hpp"

using namespace aero2::train;

namespace {

struct Batch {
  Mlp<double>::Matrix x;
  std::vector<double> actions, old_logp, adv, returns;
};

Batch make_batch(std::size_t n, Rng& rng) {
  Batch b;
  b.x.resize(3, static_cast<Eigen::Index>(n));
  for (Eigen::Index i = 0; i < b.x.size(); ++i) b.x.data()[i] = rng.uniform(-1.0, 1.0);
  for (std::size_t i = 0; i < n; ++i) {
    b.actions.push_back(rng.uniform(-1.5, 1.5));
    b.adv.push_back(rng.uniform(-2.0, 2.0));
    b.returns.push_back(rng.uniform(-3.0, 3.0));
  }
  return b;
}

std::vector<double> random_params(const Mlp<double>& net, Rng& rng) {
  std::vector<double> p(net.parameter_count());
  sb3_init(net, p.data(), 0.7, rng);
  for (auto& v : p) v += 0.05 * rng.uniform(-1.0, 1.0);  // non-zero biases too
  return p;
}

}  // namespace

TEST_CASE("actor gradient (clipped surrogate + entropy, through the MLP) matches finite differences",
          "[ppo]") {
  Rng rng(7);
  const Mlp<double> actor(3, {8, 8}, 1);
  std::vector<double> params = random_params(actor, rng);
  double log_std = -0.3;
  const std::size_t n = 16;
  Batch b = make_batch(n, rng);
  Mlp<double>::Cache cache;
  // Old log-probabilities such that the ratios spread over [0.6, 1.5] (some clipped), away from the kinks.
  actor.forward(params.data(), b.x, cache);
  for (std::size_t i = 0; i < n; ++i) {
    const double logp = gaussian_log_prob(b.actions[i], cache.out(0, static_cast<Eigen::Index>(i)), log_std);
    double ratio = 0.6 + 0.9 * static_cast<double>(i) / static_cast<double>(n - 1);
    if (std::abs(ratio - 0.8) < 0.03 || std::abs(ratio - 1.2) < 0.03) ratio += 0.05;
    b.old_logp.push_back(logp - std::log(ratio));
  }
  const double clip = 0.2, ent = 0.01;
  auto loss = [&](const std::vector<double>& p, double ls) {
    Mlp<double>::Cache c;
    actor.forward(p.data(), b.x, c);
    std::vector<double> d(n);
    double dls = 0.0;
    const auto l = actor_loss<double>(std::span<const double>(c.out.data(), n), b.actions, b.old_logp, b.adv,
                                      ls, clip, ent, d, dls);
    return l.policy_loss + ent * l.entropy_loss;
  };
  // Analytic gradient.
  actor.forward(params.data(), b.x, cache);
  Mlp<double>::Matrix d_mean(1, static_cast<Eigen::Index>(n));
  double d_log_std = 0.0;
  const auto l =
      actor_loss<double>(std::span<const double>(cache.out.data(), n), b.actions, b.old_logp, b.adv, log_std,
                         clip, ent, std::span<double>(d_mean.data(), n), d_log_std);
  CHECK(l.clip_fraction > 0.1);  // both branches of the min are exercised
  CHECK(l.clip_fraction < 0.9);
  std::vector<double> grad(params.size());
  actor.backward(params.data(), cache, d_mean, grad.data());
  const double h = 1e-6;
  double worst = 0.0;
  for (std::size_t k = 0; k < params.size(); ++k) {
    auto pp = params, pm = params;
    pp[k] += h;
    pm[k] -= h;
    const double fd = (loss(pp, log_std) - loss(pm, log_std)) / (2 * h);
    worst = std::max(worst, std::abs(fd - grad[k]) / std::max(1e-3, std::abs(fd)));
  }
  CHECK(worst < 1e-5);
  const double fd_ls = (loss(params, log_std + h) - loss(params, log_std - h)) / (2 * h);
  CHECK(d_log_std == Approx(fd_ls).epsilon(1e-6));
}

TEST_CASE("critic gradient (vf_coef·MSE through the MLP) matches finite differences", "[ppo]") {
  Rng rng(11);
  const Mlp<double> critic(3, {8, 8}, 1);
  std::vector<double> params = random_params(critic, rng);
  const std::size_t n = 12;
  const Batch b = make_batch(n, rng);
  const double vf = 0.5;
  auto loss = [&](const std::vector<double>& p) {
    Mlp<double>::Cache c;
    critic.forward(p.data(), b.x, c);
    std::vector<double> d(n);
    return vf * value_loss<double>(std::span<const double>(c.out.data(), n), b.returns, vf, d);
  };
  Mlp<double>::Cache cache;
  critic.forward(params.data(), b.x, cache);
  Mlp<double>::Matrix d_value(1, static_cast<Eigen::Index>(n));
  (void)value_loss<double>(std::span<const double>(cache.out.data(), n), b.returns, vf,
                           std::span<double>(d_value.data(), n));
  std::vector<double> grad(params.size());
  critic.backward(params.data(), cache, d_value, grad.data());
  const double h = 1e-6;
  for (std::size_t k = 0; k < params.size(); ++k) {
    auto pp = params, pm = params;
    pp[k] += h;
    pm[k] -= h;
    const double fd = (loss(pp) - loss(pm)) / (2 * h);
    INFO("parameter " << k);
    CHECK(grad[k] == Approx(fd).epsilon(1e-5).margin(1e-8));
  }
}

TEST_CASE("Gaussian log-probability and entropy match their closed forms", "[ppo]") {
  for (double log_std : {-2.0, -0.5, 0.0, 0.7}) {
    const double s = std::exp(log_std);
    for (double a : {-1.3, 0.0, 0.4, 2.0}) {
      const double mu = 0.3;
      const double pdf = std::exp(-(a - mu) * (a - mu) / (2 * s * s)) / (s * std::sqrt(2 * std::numbers::pi));
      CHECK(gaussian_log_prob(a, mu, log_std) == Approx(std::log(pdf)).epsilon(1e-12));
    }
    // Entropy −∫p log p by Simpson's rule over ±12σ.
    const int n = 20000;
    const double lo = -12 * s, hi = 12 * s, dx = (hi - lo) / n;
    double integral = 0.0;
    for (int i = 0; i <= n; ++i) {
      const double x = lo + i * dx;
      const double lp = gaussian_log_prob(x, 0.0, log_std);
      const double f = -std::exp(lp) * lp;
      integral += f * (i == 0 || i == n ? 1.0 : (i % 2 == 1 ? 4.0 : 2.0));
    }
    integral *= dx / 3.0;
    CHECK(gaussian_entropy(log_std) == Approx(integral).epsilon(1e-9));
  }
}

TEST_CASE("Adam follows PyTorch's update on a hand-computed case", "[ppo]") {
  AdamSettings s;
  s.lr = 0.1;
  s.eps = 1e-5;
  std::vector<double> p{1.0, -2.0}, m(2, 0.0), v(2, 0.0);
  // Step 1, g = (0.5, −4): m̂ = g, v̂ = g², so Δ = −lr·g/(|g| + eps).
  adam_step<double>(p, std::vector<double>{0.5, -4.0}, m, v, 1, s, 1.0);
  CHECK(p[0] == Approx(1.0 - 0.1 * 0.5 / (0.5 + 1e-5)).epsilon(1e-14));
  CHECK(p[1] == Approx(-2.0 + 0.1 * 4.0 / (4.0 + 1e-5)).epsilon(1e-14));
  // Step 2, g = (−0.25, −4), written out: m = 0.9·m + 0.1·g, v = 0.999·v + 0.001·g², bias-corrected.
  const double m2 = 0.9 * 0.05 + 0.1 * -0.25;
  const double v2 = 0.999 * 0.00025 + 0.001 * 0.0625;
  const double mhat = m2 / (1 - 0.81), vhat = v2 / (1 - 0.998001);
  const double expect0 = (1.0 - 0.1 * 0.5 / (0.5 + 1e-5)) - 0.1 * mhat / (std::sqrt(vhat) + 1e-5);
  adam_step<double>(p, std::vector<double>{-0.25, -4.0}, m, v, 2, s, 1.0);
  CHECK(p[0] == Approx(expect0).epsilon(1e-12));
}

TEST_CASE("global gradient-norm clipping scales by min(1, max/(norm + 1e-6))", "[ppo]") {
  const std::vector<double> g{3.0, 4.0};
  const double norm = std::sqrt(squared_norm<double>(g));
  CHECK(norm == Approx(5.0));
  CHECK(clip_coefficient(norm, 0.5) == Approx(0.5 / (5.0 + 1e-6)).epsilon(1e-15));
  CHECK(clip_coefficient(0.3, 0.5) == 1.0);
  // Adam sees the clipped gradient: with eps → 0 the first step is −lr·sign(g) either way, so compare m.
  AdamSettings s;
  std::vector<double> p{0.0, 0.0}, m(2, 0.0), v(2, 0.0);
  adam_step<double>(p, g, m, v, 1, s, clip_coefficient(norm, 0.5));
  CHECK(m[0] == Approx(0.1 * 3.0 * 0.5 / (5.0 + 1e-6)));
  CHECK(m[1] == Approx(0.1 * 4.0 * 0.5 / (5.0 + 1e-6)));
}

TEST_CASE("GAE on a hand-computed trajectory with a time-limit end", "[ppo]") {
  const double gamma = 0.9, lambda = 0.8;
  // Env 0: the episode hits its time limit after step 2 (the rollout already added γ·V(terminal) = γ·1.5 to
  // that reward); step 3 starts the next episode. Env 1 runs without an end and bootstraps from last_value.
  const std::vector<double> rewards{1.0, 2.0, 3.0 + gamma * 1.5, 4.0, /*env 1*/ 1.0, 1.0, 1.0, 1.0};
  const std::vector<double> values{0.5, 0.4, 0.3, 0.2, /*env 1*/ 0.0, 0.0, 0.0, 0.0};
  const std::vector<std::uint8_t> starts{1, 0, 0, 1, /*env 1*/ 0, 0, 0, 0};
  const std::vector<double> last_values{0.7, 2.0};
  const std::vector<std::uint8_t> last_dones{0, 1};  // env 1's last step ended an episode: no bootstrap
  std::vector<double> adv(8), ret(8);
  compute_gae<double>(rewards, values, starts, last_values, last_dones, 4, 2, gamma, lambda, adv, ret);
  const double a3 = 4.0 + 0.9 * 0.7 - 0.2;  // 4.43
  const double a2 = 3.0 + 0.9 * 1.5 - 0.3;  // no propagation across the episode start
  const double a1 = (2.0 + 0.9 * 0.3 - 0.4) + 0.72 * a2;
  const double a0 = (1.0 + 0.9 * 0.4 - 0.5) + 0.72 * a1;
  CHECK(adv[3] == Approx(a3));
  CHECK(adv[2] == Approx(a2));
  CHECK(adv[1] == Approx(a1));
  CHECK(adv[0] == Approx(a0));
  CHECK(ret[0] == Approx(a0 + 0.5));
  // Env 1: rewards 1, values 0, terminal after the last step.
  CHECK(adv[7] == Approx(1.0));
  CHECK(adv[6] == Approx(1.0 + 0.9 * 0.0 + 0.72 * 1.0));
  CHECK(adv[4] == Approx(1.0 + 0.72 * (1.0 + 0.72 * (1.0 + 0.72))));
}

TEST_CASE("advantages are normalised per minibatch with the unbiased std", "[ppo]") {
  std::vector<double> a{1.0, 2.0, 3.0, 4.0};
  normalise_advantages<double>(a);
  const double sd = std::sqrt(5.0 / 3.0);
  CHECK(a[0] == Approx(-1.5 / (sd + 1e-8)));
  CHECK(a[3] == Approx(1.5 / (sd + 1e-8)));
  std::vector<double> one{3.0};
  normalise_advantages<double>(one);
  CHECK(one[0] == 3.0);  // a single sample is left alone, as in SB3
}

TEST_CASE("orthogonal initialisation gives orthonormal rows or columns times the gain", "[ppo]") {
  Rng rng(3);
  for (auto [rows, cols] : {std::pair<std::size_t, std::size_t>{64, 3}, {64, 64}, {1, 64}}) {
    std::vector<double> w(rows * cols);
    const double gain = std::sqrt(2.0);
    orthogonal_init(w.data(), rows, cols, gain, rng);
    const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> m(
        w.data(), static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    const Eigen::MatrixXd g =
        rows >= cols ? Eigen::MatrixXd(m.transpose() * m) : Eigen::MatrixXd(m * m.transpose());
    const auto k = g.rows();
    CHECK((g - gain * gain * Eigen::MatrixXd::Identity(k, k)).cwiseAbs().maxCoeff() < 1e-12);
  }
}

TEST_CASE("the batched MLP agrees with its one-sample path", "[ppo]") {
  Rng rng(5);
  const Mlp<double> net(3, {64, 64}, 1);
  const std::vector<double> p = random_params(net, rng);
  Mlp<double>::Matrix x(3, 5);
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = rng.uniform(-1.0, 1.0);
  Mlp<double>::Cache c;
  net.forward(p.data(), x, c);
  // Eigen storage: GCC 12's -Wnull-dereference misfires on std::vector<double>(n) inlined here at -O2.
  Eigen::VectorXd ws(static_cast<Eigen::Index>(net.workspace_size()));
  for (Eigen::Index j = 0; j < 5; ++j)
    CHECK(net.forward_one(p.data(), x.col(j).data(), ws.data()) == Approx(c.out(0, j)).epsilon(1e-13));
}
