// The frozen PPO policy: SB3-named files, reference actions computed independently, refusal of bad files,
// the ppo controller's observation and its configuration.
#include <catch2/catch.hpp>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <numbers>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/ppo_controller.hpp"
#include "aero2/controllers/ppo_policy.hpp"
#include "aero2/controllers/safetensors.hpp"
#include "aero2/system/system_config.hpp"

using aero2::ctl::PolicyError;
using aero2::ctl::PpoPolicy;
using aero2::ctl::TensorToWrite;

namespace {

const std::string kReference = AERO2_SOURCE_DIR "/tests/data/ppo_sb3_reference.safetensors";

std::map<std::string, std::string> paper_metadata() {
  return {{"format", "aero2-ppo-policy-1"},
          {"observation", "delta_rad,pitch_step_rad,pitch_rad"},
          {"period_s", "0.1"},
          {"action_low", "-1"},
          {"action_high", "1"},
          {"action_scale_v", "24"},
          {"activation", "tanh"}};
}

// An SB3-shaped actor with small, distinct weights (obs → hidden → hidden → 1).
std::vector<TensorToWrite> actor_tensors(std::size_t obs, std::size_t hidden) {
  auto fill = [](std::size_t n, float scale) {
    std::vector<float> v(n);
    for (std::size_t i = 0; i < n; ++i) v[i] = scale * std::sin(0.37F * static_cast<float>(i) + 0.1F);
    return v;
  };
  return {{"log_std", {1}, {-0.5F}},
          {"mlp_extractor.policy_net.0.weight", {hidden, obs}, fill(hidden * obs, 0.8F)},
          {"mlp_extractor.policy_net.0.bias", {hidden}, fill(hidden, 0.1F)},
          {"mlp_extractor.policy_net.2.weight", {hidden, hidden}, fill(hidden * hidden, 0.2F)},
          {"mlp_extractor.policy_net.2.bias", {hidden}, fill(hidden, 0.1F)},
          {"action_net.weight", {1, hidden}, fill(hidden, 0.3F)},
          {"action_net.bias", {1}, {0.05F}}};
}

PpoPolicy policy_from(const std::vector<TensorToWrite>& t, const std::map<std::string, std::string>& m) {
  return PpoPolicy::from_safetensors(
      aero2::ctl::SafetensorsFile::parse(aero2::ctl::encode_safetensors(t, m)));
}

void require_policy_refused(const std::vector<TensorToWrite>& t, const std::map<std::string, std::string>& m,
                            const std::string& fragment) {
  try {
    (void)policy_from(t, m);
    FAIL("accepted a bad policy (" << fragment << ")");
  } catch (const PolicyError& e) {
    INFO(e.what());
    CHECK_THAT(e.what(), Catch::Contains(fragment));
  }
}

}  // namespace

TEST_CASE("an SB3-shaped state dict loads and reproduces independently computed actions to 1e-5", "[ppo]") {
  // tests/data/ppo_sb3_reference.py (Python standard library only) wrote the file with SB3's names and shapes
  // and computed these actions with its own forward pass.
  const PpoPolicy p = PpoPolicy::load(kReference);
  std::ifstream in(AERO2_SOURCE_DIR "/tests/data/ppo_sb3_reference.json");
  const auto ref = nlohmann::json::parse(in);
  CHECK(p.has_critic());
  CHECK(p.observation_size() == 3);
  REQUIRE(p.actor_hidden().size() == 2);
  CHECK(p.actor_hidden()[0].out == 64);
  CHECK(p.log_std() == Approx(ref["log_std"].get<double>()));
  std::vector<double> ws(p.workspace_size());
  const auto& obs = ref["observations"];
  REQUIRE(obs.size() == 32);
  int clipped = 0;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const std::vector<double> o = obs[i].get<std::vector<double>>();
    const double mean = p.mean_action(o, ws);
    const double volts = p.voltage(o, ws);
    INFO("observation " << i);
    CHECK(std::abs(mean - ref["mean_action"][i].get<double>()) <= 1e-5);
    CHECK(std::abs(volts - ref["voltage"][i].get<double>()) <= 1e-5 * 24.0);
    if (std::abs(ref["mean_action"][i].get<double>()) > 1.0) ++clipped;
  }
  CHECK(clipped > 0);  // the reference exercises the clip as well
}

TEST_CASE("policy loading refuses wrong shapes, NaN weights, strange tensors and bad metadata", "[ppo]") {
  const auto good = actor_tensors(3, 8);
  REQUIRE_NOTHROW(policy_from(good, paper_metadata()));
  SECTION("observation size does not match the first layer") {
    auto m = paper_metadata();
    m["observation"] = "delta_rad,pitch_step_rad";
    require_policy_refused(good, m, "expected [8, 2]");
  }
  SECTION("NaN weight") {
    auto t = good;
    t[3].values[5] = std::numeric_limits<float>::quiet_NaN();
    require_policy_refused(t, paper_metadata(), "non-finite value at element 5");
  }
  SECTION("infinite log_std") {
    auto t = good;
    t[0].values[0] = std::numeric_limits<float>::infinity();
    require_policy_refused(t, paper_metadata(), "non-finite");
  }
  SECTION("action head of the wrong width") {
    auto t = good;
    t[5] = {"action_net.weight", {1, 7}, std::vector<float>(7, 0.1F)};
    require_policy_refused(t, paper_metadata(), "expected [1, 8]");
  }
  SECTION("two-dimensional action") {
    auto t = good;
    t[5] = {"action_net.weight", {2, 8}, std::vector<float>(16, 0.1F)};
    require_policy_refused(t, paper_metadata(), "expected [1, 8]");
  }
  SECTION("missing tensor") {
    auto t = good;
    t.pop_back();
    require_policy_refused(t, paper_metadata(), "missing tensor \"action_net.bias\"");
  }
  SECTION("unexpected tensor") {
    auto t = good;
    t.push_back({"mlp_extractor.policy_net.6.weight", {1}, {0.0F}});
    require_policy_refused(t, paper_metadata(), "unexpected tensor");
  }
  SECTION("missing format") {
    auto m = paper_metadata();
    m.erase("format");
    require_policy_refused(good, m, "format");
  }
  SECTION("period not a number") {
    auto m = paper_metadata();
    m["period_s"] = "0.1s";
    require_policy_refused(good, m, "not a finite number");
  }
  SECTION("bounds reversed") {
    auto m = paper_metadata();
    m["action_low"] = "1";
    require_policy_refused(good, m, "action_low must be < action_high");
  }
  SECTION("unknown observation term") {
    auto m = paper_metadata();
    m["observation"] = "delta_rad,velocity,pitch_rad";
    require_policy_refused(good, m, "unknown observation term 'velocity'");
  }
  SECTION("integral term without its limit") {
    auto m = paper_metadata();
    m["observation"] = "delta_rad,pitch_rad,integral_rad_s";
    require_policy_refused(good, m, "integral_limit_rad_s");
  }
  SECTION("an unknown activation") {
    auto m = paper_metadata();
    m["activation"] = "elu";
    require_policy_refused(good, m, "activation \"elu\" is not supported");
  }
}

TEST_CASE("a policy file without an activation is refused, not assumed to be tanh", "[ppo]") {
  // Issue 14: a ReLU policy exported with safetensors.torch.save_file and no activation entry used to load
  // silently and run as tanh.
  auto m = paper_metadata();
  m.erase("activation");
  require_policy_refused(actor_tensors(3, 8), m, "missing \"activation\"");
}

TEST_CASE("a ReLU policy computes ReLU hidden layers", "[ppo]") {
  // obs → 2 hidden (ReLU) → 1: hand-computed. W0 = [[1, −1], [0.5, 2]], b0 = [0, −1]; head w = [2, −3], b =
  // 0.25.
  const std::vector<TensorToWrite> t{{"log_std", {1}, {0.0F}},
                                     {"mlp_extractor.policy_net.0.weight", {2, 2}, {1.0F, -1.0F, 0.5F, 2.0F}},
                                     {"mlp_extractor.policy_net.0.bias", {2}, {0.0F, -1.0F}},
                                     {"action_net.weight", {1, 2}, {2.0F, -3.0F}},
                                     {"action_net.bias", {1}, {0.25F}}};
  auto m = paper_metadata();
  m["observation"] = "delta_rad,pitch_rad";
  m["activation"] = "relu";
  const PpoPolicy p = policy_from(t, m);
  CHECK(p.metadata().activation == aero2::ctl::Activation::relu);
  std::vector<double> ws(p.workspace_size());
  // x = (0.3, 0.1): z = (0.2, −0.65) → relu (0.2, 0) → 2·0.2 + 0.25 = 0.65 (tanh would give 0.877…).
  const std::vector<double> a{0.3, 0.1};
  CHECK(p.mean_action(a, ws) == Approx(0.65).margin(1e-12));
  // x = (−0.2, 0.8): z = (−1, 0.5) → (0, 0.5) → −1.5 + 0.25 = −1.25, clipped to −1 → −24 V.
  const std::vector<double> b{-0.2, 0.8};
  CHECK(p.mean_action(b, ws) == Approx(-1.25).margin(1e-12));
  CHECK(p.voltage(b, ws) == Approx(-24.0).margin(1e-12));
  // The entry written for it keeps the activation.
  CHECK(aero2::ctl::policy_metadata_entries(p.metadata(), {}).at("activation") == "relu");
}

TEST_CASE("policy loading refuses a non-float dtype and names the file", "[ppo]") {
  const std::string h =
      R"({"action_net.weight":{"dtype":"F32","shape":[1,1],"data_offsets":[0,4]},)"
      R"("action_net.bias":{"dtype":"F32","shape":[1],"data_offsets":[4,8]},)"
      R"("log_std":{"dtype":"I32","shape":[1],"data_offsets":[8,12]},)"
      R"("__metadata__":{"format":"aero2-ppo-policy-1","observation":"delta_rad","period_s":"0.1",)"
      R"("action_low":"-1","action_high":"1","action_scale_v":"24","activation":"tanh"}})";
  std::vector<std::uint8_t> b(8 + h.size() + 12, 0);
  b[0] = static_cast<std::uint8_t>(h.size() & 0xFF);
  b[1] = static_cast<std::uint8_t>(h.size() >> 8);
  std::memcpy(b.data() + 8, h.data(), h.size());
  const auto path = std::filesystem::temp_directory_path() / "aero2_test_i32.safetensors";
  {
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
  }
  CHECK_THROWS_WITH(
      PpoPolicy::load(path),
      Catch::Contains(path.string()) && Catch::Contains("\"log_std\" has dtype I32; expected F32 or F64"));
  std::filesystem::remove(path);
}

TEST_CASE("ppo controller observes (delta, pitch step over one period, pitch) and starts bumplessly",
          "[ppo]") {
  aero2::ctl::PpoParams params;
  params.policy = std::make_shared<const PpoPolicy>(PpoPolicy::load(kReference));
  params.period_s = 0.1;
  aero2::ctl::PpoController c(params);
  CHECK(c.period_s() == 0.1);
  aero2::ctl::ControlInput in;
  in.pitch_rad = 0.2;
  in.reference_rad = 0.3;
  c.reset(in);
  const auto out0 = c.update(in);
  CHECK(out0.status == aero2::ctl::UpdateStatus::ok);
  CHECK(c.last_observation()[0] == Approx(-0.1));
  CHECK(c.last_observation()[1] == 0.0);  // bumpless: no pitch step right after reset
  CHECK(c.last_observation()[2] == Approx(0.2));
  in.pitch_rad = 0.25;
  const auto out1 = c.update(in);
  CHECK(c.last_observation()[1] == Approx(0.05));
  // The voltage is the policy's clipped mean times its scale.
  std::vector<double> ws(c.policy().workspace_size());
  const std::vector<double> obs{-0.05, 0.05, 0.25};
  CHECK(out1.voltage == Approx(c.policy().voltage(obs, ws)).margin(1e-12));
  CHECK(std::abs(out1.voltage) <= 24.0);
}

TEST_CASE("ppo controller with the integral term finds a bumpless integral at reset", "[ppo]") {
  // A linear policy (no hidden layers, which SB3 allows with net_arch=[]): mean = 0.5·Δ + 2·I.
  std::vector<TensorToWrite> t{{"log_std", {1}, {0.0F}},
                               {"action_net.weight", {1, 2}, {0.5F, 2.0F}},
                               {"action_net.bias", {1}, {0.0F}}};
  auto m = paper_metadata();
  m["observation"] = "delta_rad,integral_rad_s";
  m["integral_limit_rad_s"] = "0.4";
  aero2::ctl::PpoParams params;
  params.policy = std::make_shared<const PpoPolicy>(policy_from(t, m));
  aero2::ctl::PpoController c(params);
  aero2::ctl::ControlInput in;
  in.pitch_rad = 0.1;
  in.reference_rad = 0.0;
  in.applied_voltage = 6.0;
  c.reset(in);
  CHECK(c.update(in).voltage == Approx(6.0).margin(1e-6));
  // Out of reach (|mean| ≤ 0.5·0.1 + 2·0.4 < 1 → at most 20.4 V): the nearest end is used.
  in.applied_voltage = 23.0;
  c.reset(in);
  CHECK(c.update(in).voltage == Approx(24.0 * (0.05 + 0.8)).margin(1e-6));
}

TEST_CASE("controllers.ppo is parsed strictly: missing file, period mismatch, voltage range", "[ppo]") {
  const auto dir = std::filesystem::temp_directory_path() / "aero2_ppo_config_test";
  std::filesystem::create_directories(dir);
  aero2::ctl::write_safetensors(dir / "p.safetensors", actor_tensors(3, 8), paper_metadata());
  auto load = [&](const std::string& ppo, const std::string& loop = "") {
    return aero2::config::load_system_config_string("loop: {" + loop + "}\ncontrollers:\n  ppo:\n" + ppo,
                                                    dir / "test.yaml");
  };
  const auto ok = load("    policy: p.safetensors\n    period_ms: 100\n");
  REQUIRE(ok.section<aero2::ctl::PpoParams>("ppo").policy);
  CHECK(ok.section<aero2::ctl::PpoParams>("ppo").period_s == Approx(0.1));
  CHECK(aero2::config::make_controller(ok, "ppo")->name() == "ppo");
  // A missing or bad file is reported, at its key, by whoever builds the PPO (a program that runs another
  // controller does not need the file: test_config.cpp, "a copied configuration ...").
  CHECK_THROWS_WITH(aero2::config::make_controller(load("    policy: missing.safetensors\n"), "ppo"),
                    Catch::Contains("test.yaml:4") && Catch::Contains("controllers.ppo.policy") &&
                        Catch::Contains("file not found"));
  CHECK_THROWS_WITH(
      load("    policy: p.safetensors\n    period_ms: 20\n"),
      Catch::Contains("controllers.ppo.period_ms") && Catch::Contains("differs from the policy's period"));
  CHECK_THROWS_WITH(load("    policy: p.safetensors\n", "voltage_limit: 18"),
                    Catch::Contains("allow_clamping"));
  CHECK_NOTHROW(load("    policy: p.safetensors\n    allow_clamping: true\n", "voltage_limit: 18"));
  // A bad file is reported at the key, with the loader's reason.
  {
    std::ofstream bad(dir / "bad.safetensors", std::ios::binary);
    bad << "garbage";
  }
  CHECK_THROWS_WITH(aero2::config::make_controller(load("    policy: bad.safetensors\n"), "ppo"),
                    Catch::Contains("controllers.ppo.policy") && Catch::Contains("too short"));
  // Without the section there is no ppo controller, and selecting it is an error at start-up.
  const auto none = aero2::config::load_system_config_string("", dir / "none.yaml");
  CHECK_THROWS_WITH(aero2::config::make_controller(none, "ppo"), Catch::Contains("not configured"));
  CHECK_THROWS_WITH(aero2::config::load_system_config_string("controller: ppo\n", dir / "sel.yaml"),
                    Catch::Contains("controllers.ppo.policy"));
  std::filesystem::remove_all(dir);
}
