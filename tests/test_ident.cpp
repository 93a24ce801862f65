// The identification fit (ident/, aero2-ident; docs/identification.md): accuracy on random simulated plants
// it is not told, the rate estimate, the "not determined" report, the refusals (each with its message, exit
// 2 and nothing written), the files it writes, and the controllers designed from what it writes.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

#include "aero2/controllers/fast_tracking_controller.hpp"
#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/ident/fit.hpp"
#include "aero2/ident/outputs.hpp"
#include "aero2/ident/recording.hpp"
#include "aero2/system/system_config.hpp"
#include "aero2/train/train_config.hpp"
#include "ident_harness.hpp"
#include "test_eval_harness.hpp"

namespace {

using namespace aero2;
namespace fs = std::filesystem;

struct Errors {
  double j_p, k_d, k_u, imbalance, nrmse_theta;
};

Errors fit_errors(const test::TruePlant& t, ident::FitResult* out = nullptr) {
  const auto rec = test::experiment(t.params);
  const auto r = ident::fit({test::to_series(rec)}, ident::FitOptions{});
  Errors e{std::abs(r.j_p / t.j_p() - 1.0), std::abs(r.k_d / t.k_d() - 1.0), std::abs(r.k_u / t.k_u() - 1.0),
           std::abs(r.params[ident::kImbalance].value - t.params.imbalance), r.validation.nrmse_pitch};
  UNSCOPED_INFO("seed " << t.seed << ": J_p " << r.j_p << " (true " << t.j_p() << "), k_d " << r.k_d << " ("
                        << t.k_d() << "), k_u " << r.k_u << " (" << t.k_u() << "), imbalance "
                        << r.params[ident::kImbalance].value << " (" << t.params.imbalance << "), dead-zone "
                        << r.params[ident::kDeadZone].value << ", NRMSE θ " << r.validation.nrmse_pitch
                        << ", Ipopt " << r.solver_status << " in " << r.iterations << " it, " << r.wall_s
                        << " s");
  if (out) *out = r;
  return e;
}

void check_acceptance(const Errors& e) {
  CHECK(e.j_p <= 0.03);
  CHECK(e.k_u <= 0.03);
  CHECK(e.k_d <= 0.10);
  CHECK(e.imbalance <= 0.02);
  CHECK(e.nrmse_theta <= 0.05);
}

// A scratch folder with a copy of configs/sim.yaml at cfg/bench.yaml (its ../policies resolves inside the
// scratch folder, and what aero2-ident writes beside the configuration stays there).
struct IdentScratch : test::EvalScratch {
  IdentScratch() : test::EvalScratch("ident") {
    fs::create_directories(dir() / "cfg");
    fs::copy_file(fs::path(AERO2_SOURCE_DIR) / "configs" / "sim.yaml", config());
  }
  fs::path config() const { return dir() / "cfg" / "bench.yaml"; }
};

std::vector<test::RecordedTick> default_experiment(std::uint64_t seed) {
  return test::experiment(test::random_plant(seed).params);
}

}  // namespace

TEST_CASE("The rate estimate has no phase lag and little noise", "[ident]") {
  const double h = 0.002;
  std::vector<double> th;
  for (int k = 0; k < 10000; ++k) th.push_back(0.5 * std::sin(0.9 * k * h));
  const auto om = ident::rate_estimate(th, h, 0.05);
  double worst = 0.0, worst_end = 0.0;
  for (int k = 0; k < 10000; ++k) {
    const double err = std::abs(om[k] - 0.45 * std::cos(0.9 * k * h));
    (k < 25 || k >= 10000 - 25 ? worst_end : worst) =
        std::max(k < 25 || k >= 10000 - 25 ? worst_end : worst, err);
  }
  // A causal 50-ms slope would lag by 25 ms: 0.45·0.9·0.025 ≈ 0.01 rad/s. Zero phase keeps it to the
  // curvature error inside; in the first and last 50 ms the window is one-sided and lags like a causal one.
  CHECK(worst < 1e-3);
  CHECK(worst_end < 0.012);
}

TEST_CASE("The fit finds J_p, k_d, k_u and the imbalance of random plants it is not told", "[ident]") {
  // Three of the acceptance plants (all 24: scripts/ident_acceptance.sh, docs/identification.md).
  for (std::uint64_t seed : {1ULL, 2ULL, 3ULL}) check_acceptance(fit_errors(test::random_plant(seed)));
}

TEST_CASE("Acceptance on 24 random plants", "[.ident-acceptance]") {
  // The seeds of the acceptance (docs/identification.md lists the results).
  std::printf("seed  J_p err  k_d err  k_u err  |d err| [rad/s²]  NRMSE θ  fit [s]\n");
  for (std::uint64_t seed = 1; seed <= 24; ++seed) {
    ident::FitResult r;
    const Errors e = fit_errors(test::random_plant(seed), &r);
    std::printf("%4llu  %6.2f %%  %6.2f %%  %6.2f %%  %15.4f  %6.2f %%  %6.2f\n",
                static_cast<unsigned long long>(seed), 100 * e.j_p, 100 * e.k_d, 100 * e.k_u, e.imbalance,
                100 * e.nrmse_theta, r.wall_s);
    check_acceptance(e);
  }
}

TEST_CASE("A thrust map the recording cannot separate is reported as not determined", "[ident]") {
  // ±3 V only: one level cannot tell the thrust gain from the dead-zone (T = c·(3 − u_dz)).
  auto t = test::random_plant(5);
  t.params.imbalance = 0.0;  // the beam stays far from the stops: no safety intervention adds a level
  const auto rec = test::run_plan(t.params, 60000, [](std::uint64_t k) {
    const auto i = k / 4000;
    return i % 4 == 1 ? 3.0 : (i % 4 == 3 ? -3.0 : 0.0);
  });
  REQUIRE(std::none_of(rec.begin(), rec.end(), [](const auto& x) { return x.safety_limited; }));
  // Along the undetermined direction the criterion is flat and Ipopt walks it until its iteration limit;
  // 40 iterations keep the test short (the verdict is the same at 200: 31 s of CPU).
  ident::FitOptions o;
  o.max_iterations = 40;
  const auto r = ident::fit({test::to_series(rec)}, o);
  INFO("input_gain " << r.params[ident::kInputGain].value << " ± " << r.params[ident::kInputGain].std_error
                     << ", dead-zone " << r.params[ident::kDeadZone].value << " ± "
                     << r.params[ident::kDeadZone].std_error);
  CHECK_FALSE(r.params[ident::kInputGain].determined);
  CHECK_FALSE(r.params[ident::kDeadZone].determined);
  CHECK(r.params[ident::kGravityCoef].determined);  // the swing's frequency is still there
  ident::OutputContext c;
  const std::string json = ident::report_json(r, c);
  CHECK(nlohmann::json::parse(json)["parameters"]["input_gain"]["value"].is_null());
  CHECK(ident::report_markdown(r, c).find("| input_gain | not determined |") != std::string::npos);
}

TEST_CASE("aero2-ident writes the report, the figure, the sections and both configurations", "[ident]") {
  IdentScratch s;
  const auto rec = default_experiment(7);
  test::write_recording(s.dir() / "ident.csv", rec, s.config());
  const auto o = s.run("build/bin/aero2-ident ident.csv --config cfg/bench.yaml --out report");
  INFO(o.out);
  REQUIRE(o.status == 0);
  for (const char* f : {"report.md", "report.json", "fit.png", "fit.svg", "identified.yaml"}) {
    CHECK(fs::is_regular_file(s.dir() / "report" / f));
  }
  const auto truth = test::random_plant(7);
  const auto j = nlohmann::json::parse(test::read_text(s.dir() / "report" / "report.json"));
  CHECK(j["parameters"]["gravity"]["value"].get<double>() ==
        Approx(truth.params.model.gravity).epsilon(0.03));
  // The whole configuration beside the input: loads, and its model is the identified one.
  const auto cfg = config::load_system_config(s.dir() / "cfg" / "bench.identified.yaml");
  CHECK(cfg.model.gravity == Approx(j["parameters"]["gravity"]["value"].get<double>()).epsilon(1e-4));
  CHECK(cfg.model.input_gain == Approx(truth.params.model.input_gain).epsilon(0.03));
  CHECK(cfg.sim.plant.dead_zone_v == Approx(1.0).margin(0.1));
  CHECK(cfg.sim.plant.imbalance == Approx(truth.params.imbalance).margin(0.02));
  CHECK(cfg.sim.plant.encoder_counts_per_rev == 2880);
  // Everything else of the input stays as written.
  const std::string text = test::read_text(s.dir() / "cfg" / "bench.identified.yaml");
  CHECK(text.find("controller: lqi") != std::string::npos);
  CHECK(text.find("policy: ../policies/ppo_paper.safetensors") != std::string::npos);
  // The training configuration loads and randomises around the identified values.
  const auto train = train::load_train_config(s.dir() / "cfg" / "bench.identified.train.yaml");
  CHECK(train.env.inertia_scale_range[0] < 1.0);
  CHECK(train.env.inertia_scale_range[1] > 1.0);
  CHECK(train.env.imbalance_range[0] < truth.params.imbalance + 0.02);
  CHECK(train.env.imbalance_range[1] > truth.params.imbalance - 0.02);
}

TEST_CASE("aero2-ident refuses what cannot be identified, says why and writes nothing", "[ident]") {
  IdentScratch s;
  const auto good = default_experiment(3);
  struct Case {
    const char* name;
    std::vector<test::RecordedTick> rec;
    std::size_t skip;
    bool other_config;
    const char* message;
  };
  std::vector<test::RecordedTick> short_rec(good.begin(), good.begin() + 5000);  // 10 s
  auto quiet = test::run_plan(test::random_plant(3).params, 30000, [](std::uint64_t) { return 0.0; });
  // 12 V held: the beam swings onto the stop (the safety rule is not in this recording).
  std::vector<test::RecordedTick> stop;
  {
    auto p = test::random_plant(3).params;
    sim::SimPlant plant(p);
    plant.reset({0.0, 0.0});
    for (int k = 0; k < 30000; ++k) {
      const double u = k < 15000 ? 12.0 : -6.0;
      stop.push_back({k * 0.002, plant.counts_to_rad(plant.encoder_counts()), u, false});
      plant.advance(u, 0.002);
    }
  }
  const std::vector<Case> cases = {
      {"short", short_rec, 0, false, "refused (too_short): "},
      {"quiet", quiet, 0, false, "not excited: the largest voltage applied is 0.00 V"},
      {"stop", stop, 0, false, "saturated at a stop: the pitch reached"},
      {"gaps", good, 25, false, "samples are missing (gaps)"},
      {"other", good, 0, true, "written under another configuration"},
  };
  fs::copy_file(s.config(), s.dir() / "cfg" / "other.yaml");
  { std::ofstream(s.dir() / "cfg" / "other.yaml", std::ios::app) << "# another bench\n"; }
  for (const auto& c : cases) {
    INFO(c.name);
    const fs::path file = s.dir() / (std::string(c.name) + ".csv");
    test::write_recording(file, c.rec, c.other_config ? s.dir() / "cfg" / "other.yaml" : s.config(), 100,
                          c.skip);
    const auto o = s.run("build/bin/aero2-ident " + file.filename().string() +
                         " --config cfg/bench.yaml --out out-" + c.name);
    INFO(o.out);
    CHECK(o.status == 2);
    CHECK(o.out.find(c.message) != std::string::npos);
    CHECK(o.out.find(file.filename().string()) != std::string::npos);  // names the recording
    CHECK(o.out.find("nothing was written") != std::string::npos);
    CHECK_FALSE(fs::exists(s.dir() / (std::string("out-") + c.name)));
    CHECK_FALSE(fs::exists(s.dir() / "cfg" / "bench.identified.yaml"));
  }
  // No sidecar: not the experiment's recording.
  {
    const fs::path file = s.dir() / "bare.csv";
    test::write_recording(file, good, s.config());
    fs::remove(ident::sidecar_path(file));
    const auto o = s.run("build/bin/aero2-ident bare.csv --config cfg/bench.yaml --out out-bare");
    CHECK(o.status == 2);
    CHECK(o.out.find("refused (no_sidecar)") != std::string::npos);
    CHECK_FALSE(fs::exists(s.dir() / "out-bare"));
  }
}

TEST_CASE("The section replacement keeps every other line of the configuration", "[ident]") {
  const std::string in =
      "# head\nmodel:\n  gravity: 1\n  damping: 2\n\n# the backend\nbackend: sim\nplant:\n  seed: 3\n"
      "controller: lqi\n";
  const std::string out = ident::replace_sections(in, "model:\n  gravity: 9\n", "plant:\n  seed: 4\n");
  CHECK(out ==
        "# head\nmodel:\n  gravity: 9\n\n# the backend\nbackend: sim\nplant:\n  seed: 4\ncontroller: lqi\n");
  CHECK(ident::replace_sections("backend: sim\n", "model:\n", "plant:\n") ==
        "backend: sim\n\nmodel:\n\nplant:\n");
}

TEST_CASE("LQI, MPC and fast are designed on the identified model: the gains the design predicts",
          "[ident]") {
  IdentScratch s;
  // A heavy, weak bench: J_p +30 %, k_u −20 % (seed-free, so the design change is large and known).
  test::TruePlant t = test::random_plant(11);
  t.params.model = {test::kPaperModel.gravity / 1.3, test::kPaperModel.damping / 1.3,
                    test::kPaperModel.input_gain * 0.8};
  t.params.imbalance = 0.1;
  const auto rec = test::experiment(t.params);
  test::write_recording(s.dir() / "ident.csv", rec, s.config());
  const auto o = s.run("build/bin/aero2-ident ident.csv --config cfg/bench.yaml --out report");
  INFO(o.out);
  REQUIRE(o.status == 0);
  const auto paper = config::load_system_config(s.config());
  const auto cfg = config::load_system_config(s.dir() / "cfg" / "bench.identified.yaml");
  const sim::PitchModel& m = cfg.model;
  CHECK(m.gravity == Approx(t.params.model.gravity).epsilon(0.03));
  CHECK(m.input_gain == Approx(t.params.model.input_gain).epsilon(0.03));
  // Every controller's design model is the file's model:.
  CHECK(cfg.section<ctl::LqiParams>("lqi").model.gravity == m.gravity);
  CHECK(cfg.section<ctl::MpcParams>("mpc").model.input_gain == m.input_gain);
  CHECK(cfg.section<ctl::FastTrackingParams>("fast").model.damping == m.damping);

  // LQI: K is the LQ gain of the augmented identified model (computed here independently).
  const auto lqi = config::make_controller(cfg, "lqi");
  const auto* l = dynamic_cast<const ctl::LqiController*>(lqi.get());
  REQUIRE(l != nullptr);
  const auto ss = ctl::linearised_pitch_model(m);
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(3, 3), b = Eigen::MatrixXd::Zero(3, 1);
  a.topLeftCorner(2, 2) = ss.a;
  a(2, 0) = -1.0;
  b.topRows(2) = ss.b;
  Eigen::MatrixXd q =
      Eigen::Vector3d(cfg.section<ctl::LqiParams>("lqi").q[0], cfg.section<ctl::LqiParams>("lqi").q[1],
                      cfg.section<ctl::LqiParams>("lqi").q[2])
          .asDiagonal();
  Eigen::MatrixXd r(1, 1);
  r(0, 0) = cfg.section<ctl::LqiParams>("lqi").r;
  const Eigen::RowVector3d expected = ctl::lqr_gain(a, b, q, r).row(0);
  CHECK((l->gain() - expected).norm() < 1e-6 * expected.norm());
  const auto lqi_paper = config::make_controller(paper, "lqi");
  const auto& k_paper = dynamic_cast<const ctl::LqiController*>(lqi_paper.get())->gain();
  // ... and not the paper's: the state gains move with the bench (the integral gain of this cheap-control
  // design stays near √(q_i/r) whatever the model, so it is not compared).
  CHECK(std::abs(l->gain()[0] / k_paper[0] - 1.0) > 0.05);
  CHECK(std::abs(l->gain()[1] / k_paper[1] - 1.0) > 0.05);

  // MPC: the prediction model is the ZOH discretisation of the identified model.
  const auto mpc = config::make_controller(cfg, "mpc");
  const auto* mc = dynamic_cast<const ctl::MpcController*>(mpc.get());
  REQUIRE(mc != nullptr);
  const auto d = ctl::discretise_zoh(ss, cfg.section<ctl::MpcParams>("mpc").period_s);
  CHECK((mc->design().a - d.a).norm() < 1e-12);
  CHECK((mc->design().b - d.b).norm() < 1e-12);
  const auto mpc_paper = config::make_controller(paper, "mpc");
  CHECK(dynamic_cast<const ctl::MpcController*>(mpc_paper.get())->design().b[1] / mc->design().b[1] ==
        Approx(paper.model.input_gain / m.input_gain).epsilon(0.01));

  // fast: its tracking feedback is the same LQ design on the identified model.
  const auto fast = config::make_controller(cfg, "fast");
  const auto* f = dynamic_cast<const ctl::FastTrackingController*>(fast.get());
  REQUIRE(f != nullptr);
  CHECK((f->gain() - expected).norm() < 1e-6 * expected.norm());
}

TEST_CASE("PPO acceptance: identify a perturbed bench (inputs for scripts/ident_ppo_acceptance.sh)",
          "[.ident-ppo]") {
  // A bench 20 % heavier (J_p), with 10 % weaker fans (k_u), unbalanced by 0.1 rad/s², the 2880-count
  // encoder, 0.1° noise and a 1-V dead-zone; the configuration still says the paper's model. The script
  // trains on the identified training configuration and evaluates on this bench.
  const char* dir_env = std::getenv("AERO2_IDENT_PPO_DIR");
  REQUIRE(dir_env != nullptr);
  const fs::path dir = dir_env;
  fs::create_directories(dir / "cfg");
  sim::PlantParams truth = test::random_plant(1).params;
  truth.model = {test::kPaperModel.gravity / 1.2, test::kPaperModel.damping / 1.2,
                 test::kPaperModel.input_gain * 0.9};
  truth.imbalance = 0.1;
  // The bench: sim.yaml with the true plant in plant: (model: stays the paper's, as before identification).
  std::string text = test::read_text(fs::path(AERO2_SOURCE_DIR) / "configs" / "sim.yaml");
  const std::string plant =
      "plant:\n  model: {gravity: " + std::to_string(truth.model.gravity) +
      ", damping: " + std::to_string(truth.model.damping) +
      ", input_gain: " + std::to_string(truth.model.input_gain) +
      "}\n  voltage_limit: 24\n  encoder_counts_per_rev: 2880\n  noise_std_deg: 0.1\n  imbalance: 0.1\n"
      "  stops_deg: [-62, 62]\n  dead_zone_v: 1\n  seed: 1\n";
  text = ident::replace_sections(text, "model:\n  gravity: 0.8185\n  damping: 0.0503\n  input_gain: 0.0682\n",
                                 plant);
  std::string policy_line = "policy: ../policies/ppo_paper.safetensors";
  text.replace(text.find(policy_line), policy_line.size(),
               "policy: " + (fs::path(AERO2_SOURCE_DIR) / "policies" / "ppo_paper.safetensors").string());
  { std::ofstream(dir / "cfg" / "bench.yaml") << text; }
  const auto rec = test::experiment(truth);
  test::write_recording(dir / "ident.csv", rec, dir / "cfg" / "bench.yaml");
}

TEST_CASE("aero2-ident reads the binary recording like the CSV one", "[ident]") {
  IdentScratch s;
  const auto rec = default_experiment(4);
  test::write_recording(s.dir() / "ident.csv", rec, s.config());
  test::write_binary_recording(s.dir() / "ident.bin", rec, s.config());
  const auto csv = s.run("build/bin/aero2-ident ident.csv --config cfg/bench.yaml --out r-csv");
  const auto bin = s.run("build/bin/aero2-ident ident.bin --config cfg/bench.yaml --out r-bin");
  INFO(csv.out << bin.out);
  REQUIRE(csv.status == 0);
  REQUIRE(bin.status == 0);
  const auto jc = nlohmann::json::parse(test::read_text(s.dir() / "r-csv" / "report.json"));
  const auto jb = nlohmann::json::parse(test::read_text(s.dir() / "r-bin" / "report.json"));
  CHECK(jb["recordings"][0]["format"] == "binary");
  // The CSV rounds the pitch to 1e-4°; the binary keeps the double: the same fit to well inside its σ.
  for (const char* p : {"gravity", "damping", "input_gain", "imbalance"}) {
    INFO(p);
    CHECK(jb["parameters"][p]["value"].get<double>() ==
          Approx(jc["parameters"][p]["value"].get<double>()).epsilon(1e-3).margin(1e-4));
  }
}
