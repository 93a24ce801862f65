// aero2-sweep (sweep/): the expansion of a sweep file into variants, the strict errors, the resumable local
// runner on the real aero2-eval, the faulted-run marking, the scheduler's index and the Slurm scripts. The
// Slurm path itself runs on a real single-node cluster in tests/sweep/slurm_sweep_test.sh.
#include <sys/stat.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/sweep/figures.hpp"
#include "aero2/sweep/merge.hpp"
#include "aero2/sweep/plan.hpp"
#include "aero2/sweep/runner.hpp"
#include "aero2/sweep/slurm.hpp"
#include "test_daemon_harness.hpp"

namespace {

namespace fs = std::filesystem;
using namespace aero2::sweep;
using aero2::test::read_text;
using aero2::test::TempDir;

const std::string kSim = AERO2_SOURCE_DIR "/configs/sim.yaml";
const fs::path kBin = AERO2_BIN_DIR;

fs::path write(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
  return p;
}

std::string line_of(const std::string& text, const std::string& needle) {
  const auto at = text.find(needle);
  if (at == std::string::npos) return {};
  const auto from = text.rfind('\n', at) + 1;
  return text.substr(from, text.find('\n', at) - from);
}

// The ConfigError of expanding the sweep file `body` (written to DIR/bad.yaml) into DIR/bad-out, or "no
// error".
std::string config_error_of(const fs::path& dir, const std::string& body) {
  const auto f = write(dir / "bad.yaml", body);
  try {
    const SweepSpec spec = load_sweep(f);
    write_plan(spec, expand(spec), dir / "bad-out", kBin / "aero2-train");
  } catch (const aero2::config::ConfigError& e) {
    return e.what();
  }
  return "no error";
}

// A rerun of a finished two-task sweep starts nothing (o's programs would fail if they ran): both skipped.
void check_rerun_starts_nothing(const fs::path& out, const Plan& plan, const LocalOptions& o) {
  const LocalSummary s = run_local(out, plan, o);
  CHECK(s.skipped == 2);
  CHECK(s.done == 0);
  CHECK(s.failed == 0);
}

}  // namespace

TEST_CASE("a grid expands in file order, the last key fastest, with stable indices", "[sweep]") {
  TempDir tmp;
  const auto file = write(tmp.path() / "s.yaml", "base: " + kSim +
                                                     "\ncontrollers: [lqi]\n"
                                                     "set:\n  plant.seed: 7\n"
                                                     "grid:\n  plant.imbalance: [0, 0.50]\n"
                                                     "  controllers.lqi.Q.2: [100, 10, 1]\n");
  const SweepSpec spec = load_sweep(file);
  const Plan plan = expand(spec);
  REQUIRE(plan.kind == "grid");
  REQUIRE(plan.keys == std::vector<std::string>{"plant.imbalance", "controllers.lqi.Q.2"});
  REQUIRE(plan.tasks.size() == 6);
  CHECK(plan.tasks[0].values == std::vector<std::string>{"0", "100"});
  CHECK(plan.tasks[1].values == std::vector<std::string>{"0", "10"});
  CHECK(plan.tasks[3].values == std::vector<std::string>{"0.50", "100"});  // the text as written
  CHECK(plan.tasks[5].index == 5);

  const std::string v = variant_yaml(spec, plan, plan.tasks[4]);
  CHECK(line_of(v, "imbalance:") == "  imbalance: 0.50");
  CHECK(line_of(v, "seed:") == "  seed: 7");
  CHECK(v.find("Q: [10, 1, 10]") != std::string::npos);
  // The policy path of the base (../policies/...) is made absolute: the variant lives elsewhere.
  const std::string policy = line_of(v, "policy:");
  CHECK(policy ==
        "    policy: " + fs::weakly_canonical(AERO2_SOURCE_DIR "/policies/ppo_paper.safetensors").string());

  // The variants load as system configurations, and the same sweep writes the same folder again.
  write_plan(spec, plan, tmp.path() / "out");
  CHECK(fs::is_regular_file(variant_path(tmp.path() / "out", 5)));
  CHECK(read_plan(tmp.path() / "out").tasks.size() == 6);
  REQUIRE_NOTHROW(write_plan(spec, plan, tmp.path() / "out"));
  // Another sweep into the same folder is refused.
  const auto other =
      write(tmp.path() / "o.yaml", "base: " + kSim + "\ncontrollers: [lqi]\ngrid:\n  plant.imbalance: [1]\n");
  const SweepSpec ospec = load_sweep(other);
  CHECK_THROWS_WITH(write_plan(ospec, expand(ospec), tmp.path() / "out"),
                    Catch::Contains("holds another sweep"));
}

TEST_CASE("random samples are drawn from the seed alone, inside their ranges", "[sweep]") {
  TempDir tmp;
  auto sweep = [&](int seed) {
    const auto f = write(tmp.path() / (std::string("r") + std::to_string(seed) + ".yaml"),
                         "base: " + kSim +
                             "\ncontrollers: [lqi]\nrandom:\n  samples: 50\n  seed: " + std::to_string(seed) +
                             "\n  uniform:\n    plant.imbalance: [0, 2]\n"
                             "  log_uniform:\n    controllers.lqi.R: [1.0e-4, 1.0e-2]\n");
    return expand(load_sweep(f));
  };
  const Plan a = sweep(1), b = sweep(1), c = sweep(2);
  REQUIRE(a.tasks.size() == 50);
  bool differs = false;
  double lo_r = 1.0, hi_r = 0.0;
  for (std::size_t i = 0; i < 50; ++i) {
    CHECK(a.tasks[i].values == b.tasks[i].values);
    differs = differs || a.tasks[i].values != c.tasks[i].values;
    const double imb = std::stod(a.tasks[i].values[0]), r = std::stod(a.tasks[i].values[1]);
    CHECK(imb >= 0.0);
    CHECK(imb < 2.0);
    CHECK(r >= 1e-4);
    CHECK(r < 1e-2);
    lo_r = std::min(lo_r, r);
    hi_r = std::max(hi_r, r);
  }
  CHECK(differs);
  // Log-uniform: 50 samples over two decades reach both the lowest and the highest decade.
  CHECK(lo_r < 1e-3);
  CHECK(hi_r > 1e-3);
}

TEST_CASE("a bad sweep file or a bad variant is a config error naming file, line and key", "[sweep]") {
  TempDir tmp;
  auto error_of = [&](const std::string& body) { return config_error_of(tmp.path(), body); };
  const std::string head = "base: " + kSim + "\ncontrollers: [lqi]\n";
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [0]\ngird: 1\n"),
             Catch::Contains("bad.yaml:5") && Catch::Contains("gird"));
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: []\n"), Catch::Contains("plant.imbalance"));
  CHECK_THAT(error_of(head + "grid:\n  plant..x: [1]\n"), Catch::Contains("dotted"));
  CHECK_THAT(error_of("base: " + kSim + "\ncontrollers: [lqx]\ngrid:\n  plant.imbalance: [0]\n"),
             Catch::Contains("unknown controller 'lqx'"));
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [0]\nrandom:\n  samples: 2\n"),
             Catch::Contains("not both"));
  CHECK_THAT(error_of(head + "grid:\n  backend.x: [1]\n"),
             Catch::Contains("backend.x") && Catch::Contains("not a mapping"));
  CHECK_THAT(error_of(head + "grid:\n  controllers.lqi.Q.3: [1]\n"), Catch::Contains("not an index"));
  // A value the configuration refuses: found when expanding, naming the variant file, line and key.
  CHECK_THAT(
      error_of(head +
               "set:\n  control_socket.max_reference_deg: 25\ngrid:\n  loop.pitch_limit_deg: [30, 500]\n"),
      Catch::Contains("task-0001.yaml:") && Catch::Contains("pitch_limit_deg"));
  CHECK_THAT(error_of(head + "grid:\n  plant.no_such_key: [1]\n"), Catch::Contains("no_such_key"));
  CHECK_THAT(error_of("base: nowhere.yaml\ncontrollers: [lqi]\ngrid:\n  plant.imbalance: [0]\n"),
             Catch::Contains("nowhere.yaml"));
}

TEST_CASE("a value that cannot be written safely is refused with the sweep file's line", "[sweep]") {
  // Issue 30 case 7: a newline in a value broke out of the variant's header comment, and the variant gained a
  // metrics section that passed the strict check. Before the fix: "no error", and the variant had the
  // section.
  TempDir tmp;
  auto error_of = [&](const std::string& body) { return config_error_of(tmp.path(), body); };
  const std::string head = "base: " + kSim + "\ncontrollers: [lqi]\n";
  const std::string inject = R"("0\nmetrics: {listen: 0.0.0.0:9999, allow_remote: true}")";
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [" + inject + "]\n"),
             Catch::Contains("bad.yaml:4") && Catch::Contains("grid.plant.imbalance") &&
                 Catch::Contains("line break"));
  CHECK_FALSE(fs::exists(tmp.path() / "bad-out" / "variants" / "task-0000.yaml"));
  CHECK_THAT(error_of(head + "set:\n  plant.seed: " + inject + "\ngrid:\n  plant.imbalance: [0]\n"),
             Catch::Contains("bad.yaml:4") && Catch::Contains("set.plant.seed"));
  CHECK_THAT(error_of(head + "grid:\n  \"plant.imbalance\\nmetrics.listen\": [0]\n"),
             Catch::Contains("bad.yaml:4") && Catch::Contains("line break"));
  // Other control characters and the Unicode line separators (YAML 1.1 readers break lines at them).
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [\"0\\r\"]\n"), Catch::Contains("U+000D"));
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [\"0\\t1\"]\n"), Catch::Contains("U+0009"));
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [\"0\\u2028x\"]\n"), Catch::Contains("U+2028"));
  CHECK_THAT(error_of(head + "grid:\n  plant.imbalance: [\"0\\x85x\"]\n"), Catch::Contains("U+0085"));
  // What a value may hold is still written as a YAML string, quoted by the emitter, in a two-line header.
  const auto file = write(tmp.path() / "ok.yaml", head + "grid:\n  plant.imbalance: [\"0 # x: 'y'\"]\n");
  const SweepSpec spec = load_sweep(file);
  const Plan plan = expand(spec);
  const std::string variant = variant_yaml(spec, plan, plan.tasks[0]);
  CHECK(variant.rfind("# aero2-sweep task-0000: plant.imbalance=0 # x: 'y'\n# base: ", 0) == 0);
  CHECK(variant.find("\nmetrics") == std::string::npos);
}

TEST_CASE("Slurm options that cannot be written safely are refused", "[sweep]") {
  // Issue 30 case 7: newlines in --out, --time or --sbatch became shell lines of array.sbatch.
  SlurmOptions o;
  o.self = "/opt/aero2/bin/aero2-sweep";
  o.eval_program = "/opt/aero2/bin/aero2-eval";
  CHECK_NOTHROW(check_slurm_options("/shared/study", o));
  CHECK_THROWS_WITH(check_slurm_options("/shared/x\ntouch /tmp/pwned\n", o),
                    Catch::Contains("--out") && Catch::Contains("line break"));
  o.time_limit = "01:00:00\ntouch /tmp/pwned";
  CHECK_THROWS_WITH(check_slurm_options("/shared/study", o), Catch::Contains("--time"));
  o.time_limit = "1:00:00; rm -rf ~";
  CHECK_THROWS_WITH(check_slurm_options("/shared/study", o),
                    Catch::Contains("--time") && Catch::Contains("Slurm"));
  for (const std::string t : {"30", "30:00", "01:00:00", "2-00", "2-12:30", "2-12:30:00", "UNLIMITED"}) {
    o.time_limit = t;
    CHECK_NOTHROW(check_slurm_options("/shared/study", o));
  }
  o.sbatch_lines = {"--mem=1G\ntouch /tmp/pwned"};
  CHECK_THROWS_WITH(check_slurm_options("/shared/study", o), Catch::Contains("--sbatch"));
  o.sbatch_lines = {"partition=short"};
  CHECK_THROWS_WITH(check_slurm_options("/shared/study", o),
                    Catch::Contains("--sbatch") && Catch::Contains("--"));
  o.sbatch_lines = {"-p short"};
  CHECK_THROWS_WITH(check_slurm_options("/shared/study", o), Catch::Contains("--sbatch"));
  o.sbatch_lines = {"--comment=it's #1 $(x)", "--exclusive"};
  CHECK_NOTHROW(check_slurm_options("/shared/study", o));
  o.self = "/opt/ae\nro2/bin/aero2-sweep";
  CHECK_THROWS_WITH(check_slurm_options("/shared/study", o), Catch::Contains("aero2-sweep"));
}

TEST_CASE("the scheduler's task index comes from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX", "[sweep]") {
  ::unsetenv("SLURM_ARRAY_TASK_ID");
  ::unsetenv("JOB_COMPLETION_INDEX");
  CHECK_FALSE(index_from_environment().has_value());
  ::setenv("JOB_COMPLETION_INDEX", "5", 1);
  CHECK(index_from_environment() == std::optional<std::size_t>(5));
  ::setenv("SLURM_ARRAY_TASK_ID", "3", 1);
  CHECK(index_from_environment() == std::optional<std::size_t>(3));
  ::setenv("SLURM_ARRAY_TASK_ID", "3x", 1);
  CHECK_THROWS_WITH(index_from_environment(), Catch::Contains("SLURM_ARRAY_TASK_ID='3x'"));
  ::unsetenv("SLURM_ARRAY_TASK_ID");
  ::unsetenv("JOB_COMPLETION_INDEX");
}

TEST_CASE("the Slurm scripts: a job array over the variants and a merge after it", "[sweep]") {
  Plan plan;
  plan.kind = "grid";
  plan.keys = {"plant.imbalance"};
  plan.controllers = {"lqi"};
  for (std::size_t i = 0; i < 9; ++i) plan.tasks.push_back({i, {std::to_string(i)}});
  SlurmOptions o;
  o.max_parallel = 4;
  o.sbatch_lines = {"--partition=short"};
  o.self = "/opt/aero2/bin/aero2-sweep";
  o.eval_program = "/opt/aero2/bin/aero2-eval";
  const std::string array = array_script("/shared/study", plan, o);
  CHECK(array.find("#SBATCH --array=0-8%4\n") != std::string::npos);
  CHECK(array.find("#SBATCH --partition='short'\n") != std::string::npos);
  CHECK(array.find("#SBATCH --time='01:00:00'\n") != std::string::npos);
  CHECK(array.find("#SBATCH --output='/shared/study/slurm/task-%a.out'\n") != std::string::npos);
  CHECK(array.find(
            "exec '/opt/aero2/bin/aero2-sweep' task '/shared/study' --eval '/opt/aero2/bin/aero2-eval'\n") !=
        std::string::npos);
  CHECK(merge_script("/shared/study", o).find("exec '/opt/aero2/bin/aero2-sweep' merge '/shared/study'\n") !=
        std::string::npos);
  CHECK(submit_script("/shared/study").find("--dependency=afterok:${array}") != std::string::npos);
  // Every path and option quoted, for the shell and for sbatch's own reading of #SBATCH lines (which strips
  // quotes and honours backslashes like the shell, and ends the line at an unquoted #); a % of the folder is
  // doubled so that Slurm's --output patterns (%j, %a) do not expand it.
  const std::string odd = "/shared/a b'c\\d #e %j";
  o.sbatch_lines = {"--comment=it's #1"};
  const std::string hostile = array_script(odd, plan, o);
  CHECK(hostile.find(R"(#SBATCH --output='/shared/a b'\''c'\\'d #e %%j/slurm/task-%a.out')") !=
        std::string::npos);
  CHECK(hostile.find(R"(#SBATCH --comment='it'\''s #1')") != std::string::npos);
  CHECK(hostile.find(R"( task '/shared/a b'\''c'\\'d #e %j' --eval )") != std::string::npos);
  // A training sweep's array tasks also get the trainer.
  plan.train = TrainingSpec{"4096", "1", {}};
  o.train_program = "/opt/aero2/bin/aero2-train";
  CHECK(array_script("/shared/study", plan, o)
            .find("--eval '/opt/aero2/bin/aero2-eval' --train '/opt/aero2/bin/aero2-train'\n") !=
        std::string::npos);
}

TEST_CASE("run is resumable: a finished task is not redone, a faulted run is a result, marked", "[sweep]") {
  TempDir tmp;
  // loop.pitch_limit_deg 30: the ±40° steps leave the soft limit, so task 0 faults (0 V, latched) by design;
  // with the safety filter off, which would otherwise hold the beam inside its envelope (docs/safety.md).
  const auto file =
      write(tmp.path() / "s.yaml", "base: " + kSim +
                                       "\ncontrollers: [lqi]\nset:\n  control_socket.max_reference_deg: 25\n"
                                       "  safety.enabled: false\n"
                                       "grid:\n  loop.pitch_limit_deg: [30, 60]\n");
  const fs::path out = tmp.path() / "out";
  const SweepSpec spec = load_sweep(file);
  const Plan plan = expand(spec);
  write_plan(spec, plan, out);
  LocalOptions o{2, kBin / "aero2-sweep", kBin / "aero2-eval", false, {}};
  LocalSummary s = run_local(out, plan, o);
  CHECK(s.done == 2);
  CHECK(s.failed == 0);
  const MergeResult first = write_merge(out);
  REQUIRE(first.rows.size() == 2);
  CHECK(first.rows[0].status == "FAULTED");
  CHECK(first.rows[0].fault.find("pitch") != std::string::npos);
  CHECK(first.rows[1].status == "ok");
  CHECK(first.rows[1].profile_error_deg > 1.0);
  CHECK(first.rows[1].profile_error_deg < 5.0);
  const std::string md = ::read_text(out / "merged.md");
  CHECK(md.find("lqi (**FAULTED**)") != std::string::npos);
  CHECK(fs::is_regular_file(out / "lines.png"));
  CHECK(fs::is_regular_file(out / "lines.svg"));

  // Rerun with an evaluator that always fails: nothing is started, so nothing fails.
  o.eval_program = "/bin/false";
  check_rerun_starts_nothing(out, plan, o);
  // An unfinished task (its status removed, as after a kill) is run again: this time by the failing one.
  fs::remove(task_dir(out, 1) / "status.json");
  s = run_local(out, plan, o);
  CHECK(s.skipped == 1);
  CHECK(s.failed == 1);
  CHECK_FALSE(task_finished(out, 1));
  CHECK(write_merge(out).missing == 1);
  CHECK(::read_text(out / "merged.md").find("lqi (not run)") != std::string::npos);
  // With the real evaluator it finishes, and the merge is the first one, byte for byte.
  o.eval_program = kBin / "aero2-eval";
  s = run_local(out, plan, o);
  CHECK(s.done == 1);
  write_merge(out);
  CHECK(::read_text(out / "merged.md") == md);
}

TEST_CASE("aero2-sweep task refuses an index outside the sweep and a missing one", "[sweep][cli]") {
  TempDir tmp;
  const auto file =
      write(tmp.path() / "s.yaml", "base: " + kSim + "\ncontrollers: [lqi]\ngrid:\n  plant.imbalance: [0]\n");
  const std::string bin = (kBin / "aero2-sweep").string();
  const fs::path out = tmp.path() / "out";
  REQUIRE(std::system(
              (bin + " expand " + file.string() + " --out " + out.string() + " >/dev/null").c_str()) == 0);
  const std::string log = (tmp.path() / "log").string();
  int rc = std::system(("env -u SLURM_ARRAY_TASK_ID -u JOB_COMPLETION_INDEX " + bin + " task " +
                        out.string() + " --index 4 2>" + log)
                           .c_str());
  CHECK(WEXITSTATUS(rc) == 1);
  CHECK(::read_text(log).find("outside the sweep's 1 tasks") != std::string::npos);
  rc = std::system(
      ("env -u SLURM_ARRAY_TASK_ID -u JOB_COMPLETION_INDEX " + bin + " task " + out.string() + " 2>" + log)
          .c_str());
  CHECK(WEXITSTATUS(rc) == 2);
  CHECK(::read_text(log).find("no index") != std::string::npos);
  rc = std::system(
      (bin + " expand " + tmp.path().string() + "/none.yaml --out " + out.string() + " 2>" + log).c_str());
  CHECK(WEXITSTATUS(rc) == 2);
}

TEST_CASE("the sweep figures are byte-identical for the same rows", "[sweep][plot]") {
  TempDir tmp;
  Plan plan;
  plan.kind = "grid";
  plan.keys = {"plant.imbalance", "plant.noise_std_deg"};
  plan.controllers = {"lqi", "ppo"};
  std::vector<Row> rows;
  std::size_t t = 0;
  for (const char* a : {"0", "0.5", "1"})
    for (const char* b : {"0", "0.2"}) {
      for (const auto& c : plan.controllers) {
        Row r;
        r.task = t;
        r.values = {a, b};
        r.controller = c;
        r.status = t == 3 ? "FAULTED" : (t == 4 && c == "ppo" ? "missing" : "ok");
        r.profile_error_deg = 2.0 + 0.3 * static_cast<double>(t);
        r.worst_steady_error_deg = 0.1 * static_cast<double>(t);
        rows.push_back(r);
      }
      plan.tasks.push_back({t++, {a, b}});
    }
  std::string why;
  fs::create_directories(tmp.path() / "a");
  fs::create_directories(tmp.path() / "b");
  const auto stems = write_sweep_figures(plan, rows, tmp.path() / "a", why);
  REQUIRE(stems.size() == 2);
  write_sweep_figures(plan, rows, tmp.path() / "b", why);
  for (const auto& stem : stems)
    for (const char* ext : {".png", ".svg"}) {
      const auto name = stem.filename().string() + ext;
      INFO(name);
      CHECK(fs::file_size(tmp.path() / "a" / name) > 1000);
      CHECK(::read_text(tmp.path() / "a" / name) == ::read_text(tmp.path() / "b" / name));
    }
  // The faulted cell is filled with the fault colour (SVG text is stored as character references).
  CHECK(::read_text(tmp.path() / "a" / "heatmap_profile_error.svg").find("#C00000") != std::string::npos);
  // Three keys: no figure, and a reason.
  plan.keys.push_back("plant.seed");
  CHECK(write_sweep_figures(plan, rows, tmp.path() / "a", why).empty());
  CHECK(why.find("3 grid keys") != std::string::npos);
}

// Training sweeps: the base is an aero2-train configuration; `seed` and `steps` are aero2-train's arguments.
namespace {
const std::string kTrainBase = AERO2_SOURCE_DIR "/tests/sweep/tiny_train.yaml";
const fs::path kTrainSweep = AERO2_SOURCE_DIR "/tests/sweep/train-small.yaml";
}  // namespace

// Issue 25 item 9: each panel had its own colour range, so LQI's 0.02° cell was as dark as the PPO's 2.20°.
TEST_CASE("the heatmaps share one colour scale, logarithmic across orders of magnitude", "[sweep][plot]") {
  using aero2::sweep::HeatmapScale;
  const auto scale = HeatmapScale::of({0.02, 0.03, 2.0, 2.2, std::nan("")});
  CHECK(scale.log);
  CHECK(scale.lo == 0.02);
  CHECK(scale.hi == 2.2);
  CHECK(scale.shade(0.02) == 0.0);
  CHECK(scale.shade(2.2) == 1.0);
  // LQI's largest error stays light, the PPO's smallest dark: a decade apart is a third of the bar apart.
  CHECK(scale.shade(0.03) < 0.1);
  CHECK(scale.shade(2.0) > 0.95);
  CHECK(scale.shade(0.2) == Approx(std::log10(10.0) / std::log10(110.0)).margin(1e-12));
  // Within one decade, or with a zero, the scale is linear.
  const auto linear = HeatmapScale::of({2.64, 3.75});
  CHECK_FALSE(linear.log);
  CHECK(linear.shade(3.195) == Approx(0.5));
  CHECK_FALSE(HeatmapScale::of({0.0, 5.0}).log);
  // Nothing to scale: 0 … 1.
  CHECK(HeatmapScale::of({}).shade(0.5) == 0.5);
}

TEST_CASE("a training sweep: seed and steps go to aero2-train, other keys into the training file",
          "[sweep]") {
  TempDir tmp;
  const auto file = write(tmp.path() / "t.yaml", "base: " + kTrainBase +
                                                     "\ntrain:\n  steps: 4096\n"
                                                     "grid:\n  seed: [1, 2]\n"
                                                     "  environment.reward.overshoot: [0, 0.5]\n");
  const SweepSpec spec = load_sweep(file);
  REQUIRE(spec.train.has_value());
  CHECK(spec.controllers == std::vector<std::string>{kTrainedPolicyName});
  const Plan plan = expand(spec);
  REQUIRE(plan.tasks.size() == 4);
  const auto a = train_arguments(plan, plan.tasks[3]);
  CHECK(a.steps == "4096");
  CHECK(a.seed == "2");
  const std::string v = variant_yaml(spec, plan, plan.tasks[3]);
  // environment.reward is not in the base: the mapping is made (it used to be refused as "not a mapping").
  CHECK(line_of(v, "environment:") == "environment: {episode_s: 20, reward: {overshoot: 0.5}}");
  CHECK(v.find("\nseed:") == std::string::npos);  // an argument, not a key of the training file
  CHECK(line_of(v, "# aero2-train") == "# aero2-train --steps 4096 --seed 2");
  CHECK(line_of(v, "system:") ==
        "system: " + fs::weakly_canonical(AERO2_SOURCE_DIR "/configs/sim.yaml").string());
  // Written and read back: the training survives plan.json (a Slurm task reads DIR alone).
  write_plan(spec, plan, tmp.path() / "out", kBin / "aero2-train");
  const Plan back = read_plan(tmp.path() / "out");
  REQUIRE(back.train.has_value());
  CHECK(back.train->steps == "4096");
  CHECK(train_arguments(back, back.tasks[1]).seed == "1");
  CHECK(plan_json(back) == plan_json(plan));
  CHECK_FALSE(fs::exists(variant_path(tmp.path() / "out", 0).string() + ".check.log"));
}

TEST_CASE("a bad training sweep or variant is a config error naming file, line and key", "[sweep]") {
  TempDir tmp;
  auto error_of = [&](const std::string& body) { return config_error_of(tmp.path(), body); };
  const std::string head = "base: " + kTrainBase + "\ntrain: {steps: 1024}\n";
  CHECK_THAT(error_of(head + "controllers: [lqi]\ngrid:\n  seed: [1]\n"),
             Catch::Contains("controllers") && Catch::Contains("names no controllers"));
  CHECK_THAT(error_of("base: " + kTrainBase + "\ntrain: {seed: 1}\ngrid:\n  seed: [1]\n"),
             Catch::Contains("bad.yaml:2") && Catch::Contains("train.steps"));
  CHECK_THAT(error_of(head + "grid:\n  seed: [1, 1.5]\n"), Catch::Contains("'1.5' is not a whole number"));
  CHECK_THAT(error_of(head + "random:\n  samples: 2\n  uniform:\n    seed: [0, 9]\n"),
             Catch::Contains("not at random"));
  CHECK_THAT(error_of(head + "train2: 1\ngrid:\n  seed: [1]\n"), Catch::Contains("train2"));
  // Values the trainer refuses, found by aero2-train --check before any task runs: variant file, line, key.
  CHECK_THAT(error_of(head + "grid:\n  ppo.n_envs: [4, 0]\n"),
             Catch::Contains("task-0001.yaml:") && Catch::Contains("n_envs"));
  CHECK_THAT(error_of(head + "grid:\n  ppo.no_such_key: [1]\n"), Catch::Contains("no_such_key"));
  // A swept budget is a whole number ≥ 1, checked by the sweep itself.
  CHECK_THAT(error_of("base: " + kTrainBase + "\ntrain: {}\ngrid:\n  steps: [0]\n"),
             Catch::Contains("'0' is not a whole number ≥ 1"));
}

TEST_CASE("a training sweep runs resumably, a failed training is a result, marked", "[sweep][train]") {
  TempDir tmp;
  const fs::path out = tmp.path() / "out";
  const SweepSpec spec = load_sweep(kTrainSweep);
  const Plan plan = expand(spec);
  write_plan(spec, plan, out, kBin / "aero2-train");
  LocalOptions o{2, kBin / "aero2-sweep", kBin / "aero2-eval", false, kBin / "aero2-train"};
  LocalSummary s = run_local(out, plan, o);
  CHECK(s.done == 2);
  CHECK(s.failed == 0);
  const MergeResult first = write_merge(out);
  REQUIRE(first.rows.size() == 2);
  for (const auto& r : first.rows) {
    CHECK(r.controller == kTrainedPolicyName);
    CHECK(r.status == "ok");
    CHECK(r.train_steps == 2048);
    // 2048 steps leave an untrained policy far off the reference, but it ran the protocol to its end.
    CHECK(r.profile_error_deg > 1.0);
    CHECK(r.profile_error_deg < 60.0);
    CHECK(std::isfinite(r.train_final_abs_error_deg));
    CHECK(fs::is_regular_file(task_dir(out, r.task) / "policy.safetensors"));
  }
  // Two seeds, two policies: their results differ.
  CHECK(first.rows[0].profile_error_deg != first.rows[1].profile_error_deg);
  const std::string md = ::read_text(out / "merged.md");
  const std::string csv = ::read_text(out / "merged.csv");
  CHECK(csv.find(",train_steps,train_final_episode_reward,train_final_abs_error_deg,fault\n") !=
        std::string::npos);
  CHECK(fs::is_regular_file(out / "lines.svg"));

  // A rerun with a trainer that always fails starts nothing.
  o.train_program = "/bin/false";
  check_rerun_starts_nothing(out, plan, o);
  // Task 1 unfinished and a trainer that ends with an error of its own (exit 1): the task is finished, the
  // row marked FAILED with the trainer's last line.
  const fs::path fake =
      write(tmp.path() / "failing-train", "#!/bin/sh\necho 'aero2-train: error: loss is NaN' >&2\nexit 1\n");
  ::chmod(fake.c_str(), 0755);
  fs::remove(task_dir(out, 1) / "status.json");
  o.train_program = fake;
  s = run_local(out, plan, o);
  CHECK(s.done == 1);
  const MergeResult marked = write_merge(out);
  CHECK(marked.failed == 1);
  CHECK(marked.rows[1].status == "FAILED");
  CHECK(marked.rows[1].fault.find("loss is NaN") != std::string::npos);
  CHECK(::read_text(out / "merged.md").find("trained (**TRAINING FAILED**)") != std::string::npos);
  CHECK(line_of(::read_text(out / "merged.csv"), "1,2,trained,") ==
        "1,2,trained,FAILED,,,,,,,,,,aero2-train: error: loss is NaN");
  // A trainer killed by a signal is not a result: the task fails and stays unfinished.
  fs::remove(task_dir(out, 1) / "status.json");
  write(fake, "#!/bin/sh\nkill -9 $$\n");
  s = run_local(out, plan, o);
  CHECK(s.failed == 1);
  CHECK_FALSE(task_finished(out, 1));
  // With the real trainer the task is redone, and the merge is the first one, byte for byte.
  o.train_program = kBin / "aero2-train";
  s = run_local(out, plan, o);
  CHECK(s.done == 1);
  write_merge(out);
  CHECK(::read_text(out / "merged.md") == md);
  CHECK(::read_text(out / "merged.csv") == csv);
}

// Issue 25 item 11: an error a variant shows in a swept key was reported at the generated file
// (`variants/task-0000.yaml:20:3: plant.imbalence: unknown key`), not at the sweep file's line that
// docs/sweeps.md promises; an error of the base itself is reported at the base file's line.
TEST_CASE("a variant's error in a swept key names the sweep file's line, one of the base the base's",
          "[sweep]") {
  TempDir tmp;
  auto error_of = [&](const std::string& body) { return config_error_of(tmp.path(), body); };
  const std::string head = "base: " + kSim + "\ncontrollers: [lqi]\n";
  const std::string misspelt = error_of(head + "grid:\n  plant.imbalence: [0.5, 1]\n");
  INFO(misspelt);
  CHECK_THAT(misspelt, Catch::StartsWith((tmp.path() / "bad.yaml").string() + ":4:") &&
                           Catch::Contains(": grid.plant.imbalence: unknown key") &&
                           Catch::Contains("task-0000") && Catch::Contains("plant.imbalence=0.5"));
  // A value of `set` the configuration refuses: the set line, the variant as context.
  const std::string refused =
      error_of(head + "set:\n  loop.pitch_limit_deg: 500\ngrid:\n  plant.imbalance: [0]\n");
  INFO(refused);
  CHECK_THAT(refused, Catch::StartsWith((tmp.path() / "bad.yaml").string() + ":4:") &&
                          Catch::Contains(": set.loop.pitch_limit_deg: ") && Catch::Contains("task-0000"));
  // A grid value refused in the second variant only: that variant is named.
  const std::string second = error_of(
      head + "set:\n  control_socket.max_reference_deg: 25\ngrid:\n  loop.pitch_limit_deg: [30, 500]\n");
  INFO(second);
  CHECK_THAT(second, Catch::StartsWith((tmp.path() / "bad.yaml").string() + ":6:") &&
                         Catch::Contains("grid.loop.pitch_limit_deg") && Catch::Contains("task-0001.yaml:"));
  // The base itself is wrong (a key not swept): its own file and line.
  const auto base = write(tmp.path() / "base.yaml", "plant:\n  seed: 1\nplant_typo: 1\n");
  const std::string in_base =
      error_of("base: " + base.string() + "\ncontrollers: [lqi]\ngrid:\n  plant.imbalance: [0]\n");
  INFO(in_base);
  CHECK_THAT(in_base, Catch::StartsWith(base.string() + ":3:1: plant_typo: unknown key"));
}

// Issue 25 item 11: reusing an --out that holds another sweep, or files that are no sweep's, exited 1 (as a
// failed task would); it is a usage error (exit 2) with the folder named, and nothing there is changed.
TEST_CASE("aero2-sweep refuses an --out that holds another sweep or other files, exit 2", "[sweep][cli]") {
  TempDir tmp;
  const std::string bin = (kBin / "aero2-sweep").string();
  const auto one = write(tmp.path() / "one.yaml",
                         "base: " + kSim + "\ncontrollers: [lqi]\ngrid:\n  plant.imbalance: [0]\n");
  const auto two = write(tmp.path() / "two.yaml",
                         "base: " + kSim + "\ncontrollers: [lqi]\ngrid:\n  plant.imbalance: [1]\n");
  const fs::path out = tmp.path() / "out";
  const std::string log = (tmp.path() / "log").string();
  auto expand_into = [&](const fs::path& sweep, const fs::path& dir) {
    const int rc = std::system(
        (bin + " expand " + sweep.string() + " --out " + dir.string() + " >/dev/null 2>" + log).c_str());
    return WEXITSTATUS(rc);
  };
  REQUIRE(expand_into(one, out) == 0);
  const std::string plan = aero2::test::read_text(out / "plan.json");
  CHECK(expand_into(one, out) == 0);  // the same sweep again: resuming, as documented
  CHECK(expand_into(two, out) == 2);
  CHECK_THAT(aero2::test::read_text(log), Catch::Contains(out.string()) &&
                                              Catch::Contains("holds another sweep") &&
                                              Catch::Contains("use another --out"));
  CHECK(aero2::test::read_text(out / "plan.json") == plan);
  // A folder with files that are no sweep's (results of aero2-eval, say).
  const fs::path other = tmp.path() / "other";
  fs::create_directories(other);
  write(other / "summary.json", "{}\n");
  CHECK(expand_into(one, other) == 2);
  CHECK_THAT(aero2::test::read_text(log), Catch::Contains(other.string()) && Catch::Contains("not empty"));
  CHECK_FALSE(fs::exists(other / "plan.json"));
  CHECK_FALSE(fs::exists(other / "variants"));
}

TEST_CASE("a sweep's profiles: every task also runs them, the merge has a column each", "[sweep][profile]") {
  TempDir tmp;
  const auto file = write(tmp.path() / "s.yaml", "base: " + kSim +
                                                     "\ncontrollers: [lqi]\n"
                                                     "profiles: [" AERO2_SOURCE_DIR
                                                     "/configs/references/sine_0.5hz.yaml, step_20]\n"
                                                     "grid:\n  plant.imbalance: [0, 0.3]\n");
  const fs::path out = tmp.path() / "out";
  const SweepSpec spec = load_sweep(file);
  REQUIRE(spec.profiles.size() == 2);
  CHECK(profile_entry_name(spec.profiles[0]) == "sine_0.5hz");
  CHECK(profile_entry_name(spec.profiles[1]) == "step_20");
  const Plan plan = expand(spec);
  write_plan(spec, plan, out);
  CHECK(read_plan(out).profiles == spec.profiles);
  LocalOptions o{2, kBin / "aero2-sweep", kBin / "aero2-eval", false, {}};
  const LocalSummary s = run_local(out, plan, o);
  CHECK(s.done == 2);
  const MergeResult m = write_merge(out);
  REQUIRE(m.rows.size() == 2);
  for (const auto& r : m.rows) {
    REQUIRE(r.profile_errors_deg.size() == 2);
    // LQI on a 0.5-Hz ±10° sine lags far behind (issue 29 measured 8.9°); a 20° step is a few tenths.
    CHECK(r.profile_errors_deg[0] > 3.0);
    CHECK(r.profile_errors_deg[0] < 12.0);
    CHECK(r.profile_errors_deg[1] > 0.05);
    CHECK(r.profile_errors_deg[1] < 2.0);
  }
  const std::string csv = ::read_text(out / "merged.csv");
  CHECK(line_of(csv, "task,").find("sine_0.5hz_mean_abs_error_deg,step_20_mean_abs_error_deg,fault") !=
        std::string::npos);
  // A profile that is no file nor built-in, and a file beyond a variant's pitch bounds, are refused.
  CHECK(config_error_of(tmp.path(), "base: " + kSim +
                                        "\ncontrollers: [lqi]\nprofiles: [nosuch]\n"
                                        "grid:\n  plant.imbalance: [0]\n")
            .find("profiles: not a built-in profile nor a file: nosuch") != std::string::npos);
  write(tmp.path() / "far.yaml", "segments:\n  - {type: step, duration_s: 5, to_deg: 50}\n");
  CHECK(config_error_of(tmp.path(),
                        "base: " + kSim +
                            "\ncontrollers: [lqi]\nprofiles: [far.yaml]\n"
                            "set:\n  control_socket.max_reference_deg: 25\n  safety.enabled: false\n"
                            "grid:\n  loop.pitch_limit_deg: [45]\n")
            .find("far.yaml:2:5: segments[0]: reaches 50 deg") != std::string::npos);
}
