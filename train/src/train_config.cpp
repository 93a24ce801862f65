#include "aero2/train/train_config.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/sim/plant_config.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::train {

namespace {

using config::ConfigDocument;
using config::ConfigNode;

constexpr double kDeg = std::numbers::pi / 180.0;

// model:, plant: and loop: of a system configuration file (the same parsers and keys as load_system_config;
// the loop keys mirror system/src/system_config.cpp).
void read_system(const std::filesystem::path& file, TrainConfig& c) {
  const ConfigDocument doc = ConfigDocument::load_file(file);
  const ConfigNode root = doc.root();
  c.model = sim::parse_pitch_model(root.child_or_empty("model"));
  c.env.plant = sim::parse_plant(root.child_or_empty("plant"), c.model);
  const ConfigNode loop = root.child_or_empty("loop");
  c.loop.base_period_s = loop.number_in("base_period_ms", c.loop.base_period_s * 1e3, 0.1, 100.0) * 1e-3;
  c.loop.voltage_limit = loop.number_in("voltage_limit", c.loop.voltage_limit, 0.1, 24.0);
  c.loop.pitch_limit_rad =
      loop.number_in("pitch_limit_deg", c.loop.pitch_limit_rad / kDeg, 1.0, 180.0) * kDeg;
}

std::vector<std::size_t> widths(const ConfigNode& node, std::string_view key,
                                const std::vector<std::size_t>& fallback) {
  std::vector<double> fb(fallback.begin(), fallback.end());
  const auto v = node.numbers(key, fb, 0);
  std::vector<std::size_t> out;
  if (v.size() > 4) node.fail(key, "at most 4 hidden layers");
  for (double w : v) {
    if (!(w >= 1 && w <= 256) || w != std::floor(w))
      node.fail(key, "layer widths must be whole numbers in 1..256");
    out.push_back(static_cast<std::size_t>(w));
  }
  return out;
}

void parse_environment(const ConfigNode& n, TrainConfig& c) {
  EnvOptions& e = c.env;
  const auto names = n.strings("observation", {"delta_rad", "pitch_step_rad", "pitch_rad"});
  std::string joined;
  for (const auto& s : names) joined += (joined.empty() ? "" : ",") + s;
  try {
    e.observation = ctl::parse_terms(joined);
  } catch (const std::invalid_argument& ex) {
    n.fail("observation", ex.what());
  }
  e.period_s = n.number_in("period_ms", e.period_s * 1e3, 1.0, 10000.0) * 1e-3;
  if (ctl::whole_ticks(e.period_s, c.loop.base_period_s) == 0) {
    n.fail("period_ms", "must be a whole multiple of the system's loop.base_period_ms (the loop runs it so)");
  }
  const double episode_s = n.number_in("episode_s", 80.0, e.period_s, 3600.0);
  e.episode_steps = static_cast<std::size_t>(std::llround(episode_s / e.period_s));
  const std::string ref = n.choice("reference", "paper_80s", {"paper_80s", "random_steps"});
  e.reference = ref == "paper_80s" ? ReferenceKind::paper_80s : ReferenceKind::random_steps;
  e.random_step_max_rad = n.number_in("random_step_max_deg", 40.0, 0.0, 55.0) * kDeg;
  e.random_step_hold_s = n.number_in("random_step_hold_s", 10.0, e.period_s, 600.0);
  if (e.reference == ReferenceKind::random_steps && episode_s / e.random_step_hold_s > 16.0) {
    n.fail("random_step_hold_s", "an episode may hold at most 16 random targets");
  }
  const auto bounds = n.numbers("action_bounds", {-1.0, 1.0}, 2);
  if (!(bounds[0] < bounds[1])) n.fail("action_bounds", "needs low < high");
  e.action_low = bounds[0];
  e.action_high = bounds[1];
  e.action_scale_v = n.number_in("action_scale_v", 24.0, 1e-3, 1000.0);
  const double v_max = e.action_scale_v * std::max(std::abs(e.action_low), std::abs(e.action_high));
  if (v_max > e.plant.voltage_limit * (1.0 + 1e-12)) {
    n.fail("action_scale_v", "the action range exceeds plant.voltage_limit: part of it would be saturated");
  }
  const ConfigNode r = n.child_or_empty("reward");
  e.reward.abs_error = r.number_in("abs_error", 1.0, 0.0, 1e6);
  e.reward.overshoot = r.number_in("overshoot", 0.0, 0.0, 1e6);
  e.reward.action_change = r.number_in("action_change", 0.0, 0.0, 1e6);
  const bool integral = std::find(e.observation.begin(), e.observation.end(),
                                  ctl::ObservationTerm::integral_rad_s) != e.observation.end();
  const double limit = n.number_in("integral_limit_rad_s", 0.5, 1e-6, 100.0);
  e.integral_limit_rad_s = integral ? limit : 0.0;
  const auto imb = n.numbers("imbalance_range", {0.0, 0.0}, 2);
  if (imb[0] > imb[1]) n.fail("imbalance_range", "needs low ≤ high");
  if (std::abs(imb[0]) > 2.0 || std::abs(imb[1]) > 2.0) n.fail("imbalance_range", "|imbalance| ≤ 2 rad/s²");
  e.imbalance_range = {imb[0], imb[1]};
  const auto scale_range = [&](const char* key) {
    const auto range = n.numbers(key, {1.0, 1.0}, 2);
    if (range[0] > range[1]) n.fail(key, "needs low ≤ high");
    if (range[0] < 0.25 || range[1] > 4.0) n.fail(key, "scale factors lie in [0.25, 4]");
    return std::array<double, 2>{range[0], range[1]};
  };
  e.inertia_scale_range = scale_range("inertia_scale_range");
  e.input_gain_scale_range = scale_range("input_gain_scale_range");
}

void parse_ppo(const ConfigNode& n, PpoSettings& p) {
  p.n_envs = static_cast<std::size_t>(n.integer_in("n_envs", static_cast<long long>(p.n_envs), 1, 256));
  p.n_steps = static_cast<std::size_t>(n.integer_in("n_steps", static_cast<long long>(p.n_steps), 1, 100000));
  p.batch_size =
      static_cast<std::size_t>(n.integer_in("batch_size", static_cast<long long>(p.batch_size), 2, 1 << 20));
  if (p.batch_size > p.n_envs * p.n_steps) n.fail("batch_size", "larger than the rollout (n_envs·n_steps)");
  p.n_epochs =
      static_cast<std::size_t>(n.integer_in("n_epochs", static_cast<long long>(p.n_epochs), 1, 1000));
  p.learning_rate = n.number_in("learning_rate", p.learning_rate, 1e-8, 1.0);
  p.gamma = n.number_in("gamma", p.gamma, 0.0, 1.0);
  p.gae_lambda = n.number_in("gae_lambda", p.gae_lambda, 0.0, 1.0);
  p.clip_range = n.number_in("clip_range", p.clip_range, 1e-6, 10.0);
  p.ent_coef = n.number_in("ent_coef", p.ent_coef, 0.0, 10.0);
  p.vf_coef = n.number_in("vf_coef", p.vf_coef, 0.0, 100.0);
  p.max_grad_norm = n.number_in("max_grad_norm", p.max_grad_norm, 1e-6, 1e6);
  p.adam_eps = n.number_in("adam_eps", p.adam_eps, 1e-12, 1.0);
  p.log_std_init = n.number_in("log_std_init", p.log_std_init, -10.0, 5.0);
  const ConfigNode arch = n.child_or_empty("net_arch");
  p.actor_hidden = widths(arch, "pi", p.actor_hidden);
  p.critic_hidden = widths(arch, "vf", p.critic_hidden);
}

TrainConfig parse(const ConfigDocument& doc) {
  const ConfigNode root = doc.root();
  TrainConfig c;
  c.system_file = root.file("system", true);
  read_system(c.system_file, c);
  parse_environment(root.child_or_empty("environment"), c);
  parse_ppo(root.child_or_empty("ppo"), c.ppo);
  c.log_level = config::parse_log_level(root);
  doc.reject_unknown_keys();
  return c;
}

}  // namespace

TrainConfig load_train_config(const std::filesystem::path& file) {
  TrainConfig c = parse(ConfigDocument::load_file(file));
  c.file = file;
  return c;
}

TrainConfig load_train_config_string(std::string_view text, const std::filesystem::path& pretend_file) {
  TrainConfig c = parse(ConfigDocument::load_string(text, pretend_file));
  c.file = pretend_file;
  return c;
}

std::string repository_path(const std::filesystem::path& path) {
  std::error_code ec;
  const auto full = std::filesystem::weakly_canonical(std::filesystem::absolute(path, ec), ec);
  if (ec) return path.filename().string();
  for (auto dir = full.parent_path(); !dir.empty(); dir = dir.parent_path()) {
    const bool root = std::filesystem::exists(dir / ".git", ec) ||
                      (std::filesystem::is_directory(dir / "train" / "configs", ec) &&
                       std::filesystem::is_directory(dir / "policies", ec));
    if (root) return full.lexically_relative(dir).string();
    if (dir == dir.root_path()) break;
  }
  return full.filename().string();
}

}  // namespace aero2::train
