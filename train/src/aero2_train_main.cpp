// aero2-train: PPO with Stable-Baselines3's defaults on the simulated plant (paper §III-C), exported as a
// frozen safetensors policy the ppo controller loads.
// (docs/ppo.md shows its --help). Exit codes: 0 done, 1 an error while training, 2 a usage or configuration
// error.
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

#include "aero2/base/log.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/controllers/ppo_controller.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/plot.hpp"
#include "aero2/system/system_config.hpp"
#include "aero2/train/ppo_trainer.hpp"
#include "aero2/train/train_config.hpp"

namespace {

using aero2::train::IterationStats;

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
  ev::Panel p1{"mean |θ − r| over the 80-s episode", "deg", {err, det}};
  p1.y_min = 0.0;
  ev::Panel p2{"mean episode reward (SB3 ep_rew_mean)", "reward", {rew}};
  ev::Panel p3{"exploration: action standard deviation", "action units", {sd}};
  p3.y_min = 0.0;
  fig.panels = {p1, p2, p3};
  ev::write_figure(fig, prefix);
}

}  // namespace

int main(int argc, char** argv) {
  aero2::log::init("aero2-train");
#ifdef AERO2_TRAIN_X86_64_V3
  // This file is built for the baseline ISA, so the check itself runs anywhere.
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    spdlog::error(
        "built for x86-64-v3 (AVX2, FMA), which this CPU lacks; rebuild with "
        "-DAERO2_TRAIN_X86_64_V3=OFF");
    return 1;
  }
#endif
  std::string log_level;
  std::string config_path, out_path, summary_path, checkpoint_path, resume_path, curve_prefix;
  std::uint64_t steps = 0, seed = 0, checkpoint_every = 100000;
  unsigned threads = 2;
  std::size_t eval_every = 10;
  bool no_protocol = false, quiet = false, check_only = false;
  // The command as the policy's metadata records it: file arguments relative to the repository.
  std::string command = "aero2-train";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const std::string prev = i > 1 ? argv[i - 1] : "";
    const bool file_value = prev == "--config" || prev == "--out" || prev == "--summary" ||
                            prev == "--checkpoint" || prev == "--resume" || prev == "--curve";
    command += " " + (file_value ? aero2::train::repository_path(a) : a);
  }

  CLI::App app{
      "Trains PPO (Stable-Baselines3 defaults) on the simulated plant and writes a safetensors policy.",
      "aero2-train"};
  aero2::cli::configure(app);
  app.footer("Exit codes: 0 done, 1 an error while training, 2 usage or configuration.");
  app.add_option("--config", config_path, "Training configuration (YAML)")->type_name("FILE")->required();
  app.add_option("--steps", steps, "Environment steps to train to")
      ->type_name("N")
      ->required()
      ->check(CLI::PositiveNumber.description(""));
  app.add_option("--seed", seed, "Seed of every random stream of the run")
      ->type_name("S")
      ->capture_default_str();
  app.add_option("--out", out_path, "Where the policy goes (safetensors)")->type_name("POLICY")->required();
  app.add_option("--summary", summary_path, "Also write a JSON summary here")->type_name("JSON");
  app.add_option("--threads", threads, "Worker threads; the result does not depend on T")
      ->type_name("T")
      ->check(CLI::Range(1U, 64U).description(""))
      ->capture_default_str();
  app.add_option("--checkpoint", checkpoint_path, "Where checkpoints go (default POLICY.ckpt)")
      ->type_name("FILE");
  app.add_option("--checkpoint-every", checkpoint_every, "Steps between checkpoints (0: none)")
      ->type_name("STEPS")
      ->capture_default_str();
  app.add_option("--resume", resume_path, "Continue from a checkpoint (same config and seed) up to --steps")
      ->type_name("FILE")
      ->check(CLI::ExistingFile.description(""));
  app.add_option("--curve", curve_prefix,
                 "Training curve PREFIX.csv, PREFIX.png and PREFIX.svg (default: POLICY without extension + "
                 "_curve)")
      ->type_name("PREFIX");
  app.add_option("--eval-every", eval_every, "A deterministic 80-s episode every K iterations for the curve")
      ->type_name("K")
      ->capture_default_str();
  app.add_flag("--no-protocol", no_protocol, "Skip the final aero2-eval protocol run of the exported policy");
  app.add_flag("--quiet", quiet, "No progress lines on stderr");
  app.add_flag("--check", check_only,
               "Only check the configuration and the arguments (exit 0 or 2), train nothing");
  aero2::cli::add_log_level(app, log_level);
  if (const auto code = aero2::cli::parse(app, argc, argv)) return *code;
  aero2::log::set_level(aero2::log::pick_level(log_level, "info"));
  const bool protocol = !no_protocol;
  if (checkpoint_path.empty()) checkpoint_path = out_path + ".ckpt";
  if (curve_prefix.empty()) {
    const std::filesystem::path p(out_path);
    curve_prefix = (p.parent_path() / p.stem()).string() + "_curve";
  }

  try {
    const auto config = aero2::train::load_train_config(config_path);
    aero2::log::set_level(aero2::log::pick_level(log_level, config.log_level));
    if (check_only) return 0;  // aero2-sweep checks each training variant so before any task runs
    aero2::train::PpoTrainer trainer(config, seed, threads);
    if (!resume_path.empty()) {
      trainer.load_checkpoint(resume_path);
      spdlog::info("resumed {} at {} steps", resume_path, trainer.steps());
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
    // Ends the progress bar: a terminal display redrawn with \r, not log entries (docs/architecture.md).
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
        "update chunks on two threads); policy %s; curve %s.csv/.png/.svg\n",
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
      aero2::ctl::PpoParams ppo;
      ppo.policy_file = out_path;
      ppo.policy = std::make_shared<const aero2::ctl::PpoPolicy>(aero2::ctl::PpoPolicy::load(out_path));
      ppo.period_s = ppo.policy->metadata().period_s;
      sys.controllers.put("ppo", std::move(ppo));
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
    // SB3's ep_rew_mean at the end (the last 100 episodes; null before the first episode ended).
    summary["final_mean_episode_reward"] = trainer.history().back().mean_episode_reward;
    summary["seed"] = seed;
    summary["threads"] = threads;
    if (!summary_path.empty()) {
      std::ofstream out(summary_path);
      if (!out) throw std::runtime_error(summary_path + ": cannot write");
      out << summary.dump(2) << "\n";
    }
    return 0;
  } catch (const aero2::config::ConfigError& e) {
    spdlog::error("{}", e.what());
    return 2;
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
}
