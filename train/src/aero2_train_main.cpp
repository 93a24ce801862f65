// aero2-train: PPO with Stable-Baselines3's defaults on the simulated plant (paper §III-C), exported as a
// frozen safetensors policy the ppo controller loads.
//
//   aero2-train --config FILE --steps N --seed S --out POLICY [--summary JSON] [--threads T]
//               [--checkpoint FILE] [--checkpoint-every STEPS] [--resume FILE] [--curve PREFIX]
//               [--eval-every ITERATIONS] [--no-protocol] [--quiet]
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/config/system_config.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/png_plot.hpp"
#include "aero2/train/ppo_trainer.hpp"
#include "aero2/train/train_config.hpp"

namespace {

using aero2::train::IterationStats;

void usage(std::FILE* to) {
  std::fprintf(
      to,
      "usage: aero2-train --config FILE --steps N --seed S --out POLICY [--summary JSON] [--threads T]\n"
      "                   [--checkpoint FILE] [--checkpoint-every STEPS] [--resume FILE] [--curve PREFIX]\n"
      "                   [--eval-every ITERATIONS] [--no-protocol] [--quiet]\n"
      "Trains PPO (Stable-Baselines3 defaults) on the simulated plant and writes a safetensors policy.\n"
      "  --threads T          worker threads (default 2); the result does not depend on T\n"
      "  --checkpoint FILE    where checkpoints go (default POLICY.ckpt), every --checkpoint-every steps\n"
      "                       (default 100000; 0 = none)\n"
      "  --resume FILE        continue from a checkpoint (same config and seed) up to --steps\n"
      "  --curve PREFIX       training curve PREFIX.csv and PREFIX.png (default: POLICY without extension\n"
      "                       + _curve)\n"
      "  --eval-every K       a deterministic 80-s episode every K iterations for the curve (default 10)\n"
      "  --no-protocol        skip the final aero2-eval protocol run of the exported policy\n");
}

std::string human(double v) {
  char buf[32];
  if (v >= 1e6) {
    std::snprintf(buf, sizeof buf, "%.2fM", v / 1e6);
  } else if (v >= 1e3) {
    std::snprintf(buf, sizeof buf, "%.1fk", v / 1e3);
  } else {
    std::snprintf(buf, sizeof buf, "%.0f", v);
  }
  return buf;
}

void print_progress(const IterationStats& s, std::uint64_t target, std::uint64_t start_steps, double run_wall,
                    bool tty) {
  const double frac = std::min(1.0, static_cast<double>(s.steps) / static_cast<double>(target));
  const double rate = run_wall > 0.0 ? static_cast<double>(s.steps - start_steps) / run_wall : 0.0;
  const double left = rate > 0.0 ? static_cast<double>(target > s.steps ? target - s.steps : 0) / rate : 0.0;
  constexpr int kWidth = 28;
  const int filled = static_cast<int>(frac * kWidth);
  std::string bar(static_cast<std::size_t>(filled), '#');
  bar.resize(kWidth, '.');
  std::fprintf(
      stderr,
      "%s[%s] %3.0f%% %s/%s steps | %s steps/s | ep_rew %.1f | |d| %.2f deg | std %.3f | left %.0f s%s",
      tty ? "\r" : "", bar.c_str(), frac * 100.0, human(static_cast<double>(s.steps)).c_str(),
      human(static_cast<double>(target)).c_str(), human(rate).c_str(), s.mean_episode_reward,
      s.mean_episode_abs_error_deg, s.action_std, left, tty ? "   " : "\n");
  std::fflush(stderr);
}

void write_curve(const std::vector<IterationStats>& h, const std::string& prefix, std::uint64_t seed) {
  {
    std::ofstream csv(prefix + ".csv");
    if (!csv) throw std::runtime_error(prefix + ".csv: cannot write");
    csv << "steps,wall_s,mean_episode_reward,mean_episode_abs_error_deg,episodes,policy_loss,value_loss,"
           "entropy_loss,approx_kl,clip_fraction,explained_variance,action_std,eval_abs_error_deg\n";
    char line[512];
    for (const auto& s : h) {
      std::snprintf(line, sizeof line, "%llu,%.4f,%.6g,%.6g,%zu,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%s\n",
                    static_cast<unsigned long long>(s.steps), s.wall_s, s.mean_episode_reward,
                    s.mean_episode_abs_error_deg, s.episodes, s.policy_loss, s.value_loss, s.entropy_loss,
                    s.approx_kl, s.clip_fraction, s.explained_variance, s.action_std,
                    s.eval_abs_error_deg >= 0.0 ? std::to_string(s.eval_abs_error_deg).c_str() : "");
      csv << line;
    }
  }
  namespace ev = aero2::eval;
  ev::Figure fig;
  fig.title = "aero2-train PPO, seed " + std::to_string(seed);
  fig.x_label = "environment steps";
  ev::Series err{"episodes (stochastic, last 100)", {}, {}, 0, false};
  ev::Series det{"deterministic 80-s episode", {}, {}, 0, true};
  ev::Series rew{"mean episode reward", {}, {}, 0, false};
  ev::Series sd{"action std", {}, {}, 0, false};
  for (const auto& s : h) {
    const double x = static_cast<double>(s.steps);
    err.x.push_back(x);
    err.y.push_back(s.mean_episode_abs_error_deg);
    rew.x.push_back(x);
    rew.y.push_back(s.mean_episode_reward);
    sd.x.push_back(x);
    sd.y.push_back(s.action_std);
    if (s.eval_abs_error_deg >= 0.0) {
      det.x.push_back(x);
      det.y.push_back(s.eval_abs_error_deg);
    }
  }
  ev::Panel p1{"mean |theta - r| over the 80-s episode", "deg", {err, det}, 0.0, std::nullopt};
  ev::Panel p2{"mean episode reward (SB3 ep_rew_mean)", "reward", {rew}, std::nullopt, std::nullopt};
  ev::Panel p3{"exploration: action standard deviation", "action units", {sd}, 0.0, std::nullopt};
  fig.panels = {p1, p2, p3};
  ev::write_png(fig, prefix + ".png");
}

}  // namespace

int main(int argc, char** argv) {
#ifdef AERO2_TRAIN_X86_64_V3
  // This file is built for the baseline ISA, so the check itself runs anywhere.
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    std::fprintf(stderr,
                 "aero2-train: built for x86-64-v3 (AVX2, FMA), which this CPU lacks; rebuild with "
                 "-DAERO2_TRAIN_X86_64_V3=OFF\n");
    return 1;
  }
#endif
  std::string config_path, out_path, summary_path, checkpoint_path, resume_path, curve_prefix;
  std::uint64_t steps = 0, seed = 0, checkpoint_every = 100000;
  unsigned threads = 2;
  std::size_t eval_every = 10;
  bool have_steps = false, have_seed = false, protocol = true, quiet = false;
  // The command as the policy's metadata records it: file arguments relative to the repository.
  std::string command = "aero2-train";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool file_value =
        i > 1 && (std::string(argv[i - 1]) == "--config" || std::string(argv[i - 1]) == "--out" ||
                  std::string(argv[i - 1]) == "--summary" || std::string(argv[i - 1]) == "--checkpoint" ||
                  std::string(argv[i - 1]) == "--resume" || std::string(argv[i - 1]) == "--curve");
    command += " " + (file_value ? aero2::train::repository_path(a) : a);
  }
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string arg = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw std::invalid_argument(arg + " needs a value");
        return argv[++i];
      };
      auto whole = [&](const std::string& v) -> std::uint64_t {
        std::size_t pos = 0;
        const unsigned long long n = std::stoull(v, &pos);
        if (pos != v.size() || v.empty() || v[0] == '-')
          throw std::invalid_argument(arg + " takes a whole number");
        return n;
      };
      if (arg == "--config") {
        config_path = value();
      } else if (arg == "--steps") {
        steps = whole(value());
        have_steps = true;
      } else if (arg == "--seed") {
        seed = whole(value());
        have_seed = true;
      } else if (arg == "--out") {
        out_path = value();
      } else if (arg == "--summary") {
        summary_path = value();
      } else if (arg == "--threads") {
        threads = static_cast<unsigned>(whole(value()));
        if (threads < 1 || threads > 64) throw std::invalid_argument("--threads takes 1..64");
      } else if (arg == "--checkpoint") {
        checkpoint_path = value();
      } else if (arg == "--checkpoint-every") {
        checkpoint_every = whole(value());
      } else if (arg == "--resume") {
        resume_path = value();
      } else if (arg == "--curve") {
        curve_prefix = value();
      } else if (arg == "--eval-every") {
        eval_every = static_cast<std::size_t>(whole(value()));
      } else if (arg == "--no-protocol") {
        protocol = false;
      } else if (arg == "--quiet") {
        quiet = true;
      } else if (arg == "-h" || arg == "--help") {
        usage(stdout);
        return 0;
      } else {
        throw std::invalid_argument("unknown argument '" + arg + "'");
      }
    }
    if (config_path.empty() || out_path.empty() || !have_steps || !have_seed) {
      throw std::invalid_argument("--config, --steps, --seed and --out are required");
    }
    if (steps == 0) throw std::invalid_argument("--steps must be > 0");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aero2-train: %s\n", e.what());
    usage(stderr);
    return 2;
  }
  if (checkpoint_path.empty()) checkpoint_path = out_path + ".ckpt";
  if (curve_prefix.empty()) {
    const std::filesystem::path p(out_path);
    curve_prefix = (p.parent_path() / p.stem()).string() + "_curve";
  }

  try {
    const auto config = aero2::train::load_train_config(config_path);
    aero2::train::PpoTrainer trainer(config, seed, threads);
    if (!resume_path.empty()) {
      trainer.load_checkpoint(resume_path);
      std::fprintf(stderr, "aero2-train: resumed %s at %llu steps\n", resume_path.c_str(),
                   static_cast<unsigned long long>(trainer.steps()));
    }
    const bool tty = isatty(STDERR_FILENO) != 0;
    const std::uint64_t start_steps = trainer.steps();
    const auto start = std::chrono::steady_clock::now();
    auto last_print = start - std::chrono::seconds(10);
    std::uint64_t next_checkpoint =
        checkpoint_every == 0 ? UINT64_MAX : (trainer.steps() / checkpoint_every + 1) * checkpoint_every;
    std::size_t iteration = trainer.history().size();
    double last_progress_frac = -1.0;
    while (trainer.steps() < steps) {
      IterationStats s = trainer.iterate();
      ++iteration;
      const bool last = trainer.steps() >= steps;
      if (eval_every > 0 && (iteration % eval_every == 0 || last)) {
        trainer.record_evaluation(trainer.evaluate_deterministic());
        s = trainer.history().back();
      }
      const auto now = std::chrono::steady_clock::now();
      const double run_wall = std::chrono::duration<double>(now - start).count();
      const double frac = static_cast<double>(s.steps) / static_cast<double>(steps);
      if (!quiet && (tty ? (now - last_print > std::chrono::milliseconds(250) || last)
                         : (frac - last_progress_frac >= 0.1 || last))) {
        print_progress(s, steps, start_steps, run_wall, tty);
        last_print = now;
        last_progress_frac = frac;
      }
      if (trainer.steps() >= next_checkpoint && !last) {
        trainer.save_checkpoint(checkpoint_path);
        next_checkpoint = (trainer.steps() / checkpoint_every + 1) * checkpoint_every;
      }
    }
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (!quiet && tty) std::fprintf(stderr, "\n");
    if (checkpoint_every != 0) trainer.save_checkpoint(checkpoint_path);

    trainer.export_policy(out_path, {{"command", command}});
    write_curve(trainer.history(), curve_prefix, seed);
    const std::uint64_t trained = trainer.steps() - start_steps;
    double rollout_s = 0.0, update_s = 0.0;
    std::size_t chunks = 0, parallel = 0;
    for (const auto& h : trainer.history()) {
      rollout_s += h.rollout_s;
      update_s += h.update_s;
      chunks += h.chunks;
      parallel += h.parallel_chunks;
    }
    const double rate = wall > 0.0 ? static_cast<double>(trained) / wall : 0.0;
    std::printf(
        "trained %llu steps in %.2f s (%.0f steps/s, %u threads; rollouts %.2f s, updates %.2f s, %.0f%% of "
        "update chunks on two threads); policy %s; curve %s.csv/.png\n",
        static_cast<unsigned long long>(trained), wall, rate, threads, rollout_s, update_s,
        chunks ? 100.0 * static_cast<double>(parallel) / static_cast<double>(chunks) : 0.0, out_path.c_str(),
        curve_prefix.c_str());

    // The exported file, loaded as the daemon loads it, through aero2-eval's protocol on the system's plant.
    nlohmann::json summary = {{"steps", trainer.steps()}, {"wall_s", wall}, {"steps_per_second", rate}};
    double final_metric = trainer.history().back().eval_abs_error_deg;
    if (protocol) {
      aero2::config::SystemConfig sys;
      sys.file = config.system_file;
      sys.model = config.model;
      sys.loop = config.loop;
      sys.sim.plant = config.env.plant;
      sys.controller = "ppo";
      sys.ppo.policy_file = out_path;
      sys.ppo.policy = std::make_shared<const aero2::ctl::PpoPolicy>(aero2::ctl::PpoPolicy::load(out_path));
      sys.ppo.period_s = sys.ppo.policy->metadata().period_s;
      aero2::eval::EvaluationOptions eo;
      eo.threads = threads;
      const auto ev = aero2::eval::evaluate(sys, {"ppo"}, eo).at(0);
      final_metric = ev.profile_mean_abs_error_deg;
      double worst = 0.0;
      nlohmann::json steps_json = nlohmann::json::array();
      for (const auto& m : ev.step_metrics) {
        worst = std::max(worst, std::abs(m.steady_state_error));
        steps_json.push_back({{"target_deg", m.target},
                              {"steady_state_error_deg", m.steady_state_error},
                              {"overshoot_pct", m.overshoot_pct},
                              {"rise_time_s", std::isfinite(m.rise_time_s) ? nlohmann::json(m.rise_time_s)
                                                                           : nlohmann::json()}});
      }
      summary["max_abs_steady_state_error_deg"] = worst;
      summary["step_tests"] = steps_json;
      summary["faulted"] = ev.faulted;
      if (ev.faulted) summary["fault"] = ev.fault;
      std::printf(
          "aero2-eval protocol on %s: 80-s mean |theta - r| %.3f deg; worst |e_inf| over the 8 steps %.3f "
          "deg%s\n",
          config.system_file.string().c_str(), final_metric, worst, ev.faulted ? " (FAULTED)" : "");
      if (ev.faulted) std::printf("fault: %s\n", ev.fault.c_str());
    }
    summary["final_mean_abs_error_deg"] = final_metric;
    summary["seed"] = seed;
    summary["threads"] = threads;
    if (!summary_path.empty()) {
      std::ofstream out(summary_path);
      if (!out) throw std::runtime_error(summary_path + ": cannot write");
      out << summary.dump(2) << "\n";
    }
    return 0;
  } catch (const aero2::config::ConfigError& e) {
    std::fprintf(stderr, "aero2-train: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aero2-train: %s\n", e.what());
    return 1;
  }
}
