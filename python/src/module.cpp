// aero2._core: the C++ parts the Python package `aero2` wraps (python/aero2/__init__.py; docs/python.md).
// Everything here is the product's own code — SimPlant, the trainer's PitchEnv, PpoPolicy, the evaluation
// protocol — bound, not re-implemented. Not real-time code: the module is for research and tests.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/controllers/ppo_policy.hpp"
#include "aero2/controllers/safetensors.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/profile_runs.hpp"
#include "aero2/eval/report.hpp"
#include "aero2/sim/plant_model.hpp"
#include "aero2/system/system_config.hpp"
#include "aero2/train/pitch_env.hpp"
#include "aero2/train/train_config.hpp"
#include "python_controller.hpp"

namespace py = pybind11;

namespace {

using aero2::ctl::PpoPolicy;
using aero2::sim::PlantParams;
using aero2::sim::SimPlant;
using aero2::train::EnvOptions;
using aero2::train::PitchEnv;

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

py::array_t<float> to_array(std::span<const float> v) {
  py::array_t<float> a(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}
py::array_t<double> to_array(std::span<const double> v) {
  py::array_t<double> a(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

// The trainer's environment with its buffers: what aero2-train steps, one instance (python/aero2/env.py
// puts the Gymnasium API on it).
class EnvCore {
 public:
  EnvCore(const std::optional<std::filesystem::path>& train_config, std::uint64_t seed)
      : options_(train_config ? aero2::train::load_train_config(*train_config).env : EnvOptions{}),
        env_(options_, seed),
        obs_(env_.observation_size()),
        terminal_(env_.observation_size()) {}

  void reset() { env_.reset(obs_); }

  aero2::train::StepResult step(double action) {
    const double a = std::clamp(action, options_.action_low, options_.action_high);
    last_action_ = a;
    return env_.step(a, obs_, terminal_);
  }

  const EnvOptions& options() const { return options_; }
  const PitchEnv& env() const { return env_; }
  std::span<const float> obs() const { return obs_; }
  std::span<const float> terminal() const { return terminal_; }
  double last_action() const { return last_action_; }

 private:
  EnvOptions options_;
  PitchEnv env_;
  std::vector<float> obs_;
  std::vector<float> terminal_;
  double last_action_ = 0.0;
};

// A policy evaluated on one observation (1-D) or a batch (2-D, one row per observation).
template <class F>
py::object policy_apply(const PpoPolicy& p, const Array& obs, F&& f) {
  const std::size_t n = p.observation_size();
  std::vector<double> ws(p.workspace_size());
  if (obs.ndim() == 1) {
    if (static_cast<std::size_t>(obs.shape(0)) != n)
      throw py::value_error("observation has " + std::to_string(obs.shape(0)) + " values; the policy takes " +
                            std::to_string(n));
    return py::float_(f(std::span<const double>(obs.data(), n), std::span<double>(ws)));
  }
  if (obs.ndim() != 2 || static_cast<std::size_t>(obs.shape(1)) != n)
    throw py::value_error("observations must be shaped (" + std::to_string(n) + ",) or (N, " +
                          std::to_string(n) + ")");
  const auto rows = static_cast<std::size_t>(obs.shape(0));
  py::array_t<double> out(static_cast<py::ssize_t>(rows));
  double* o = out.mutable_data();
  for (std::size_t i = 0; i < rows; ++i)
    o[i] = f(std::span<const double>(obs.data() + i * n, n), std::span<double>(ws));
  return out;
}

// One run's samples as numpy arrays (the columns of aero2-eval's CSV, at full precision).
py::dict run_arrays(const aero2::rt::VirtualRunResult& r) {
  const auto n = static_cast<py::ssize_t>(r.samples.size());
  py::array_t<double> t(n), ref(n), pitch(n), truth(n), volts(n);
  py::array_t<bool> ran(n);
  for (py::ssize_t i = 0; i < n; ++i) {
    const auto& s = r.samples[static_cast<std::size_t>(i)];
    t.mutable_at(i) = s.time_s;
    ref.mutable_at(i) = s.reference_rad;
    pitch.mutable_at(i) = s.pitch_rad;
    truth.mutable_at(i) = s.truth_pitch_rad;
    volts.mutable_at(i) = s.voltage;
    ran.mutable_at(i) = s.controller_ran;
  }
  py::dict d;
  d["t_s"] = t;
  d["reference_rad"] = ref;
  d["pitch_rad"] = pitch;
  d["true_pitch_rad"] = truth;
  d["voltage"] = volts;
  d["controller_ran"] = ran;
  d["faulted"] = r.faulted;
  return d;
}

// (summary.json's text, {run name: arrays}) for one evaluated controller.
py::tuple evaluation_result(const std::vector<aero2::eval::ControllerEvaluation>& results,
                            const aero2::config::SystemConfig& config) {
  py::dict runs;
  for (const auto& ev : results) {
    py::dict per;
    per[py::str(ev.profile.name)] = run_arrays(ev.profile.result);
    for (const auto& s : ev.steps) per[py::str(s.name)] = run_arrays(s.result);
    runs[py::str(ev.controller)] = per;
  }
  return py::make_tuple(aero2::eval::summary_json(results, config), runs);
}

py::tuple evaluate_named(const std::filesystem::path& config_path, const std::vector<std::string>& names,
                         unsigned threads) {
  const auto config = aero2::config::load_system_config(config_path);
  for (const auto& n : names) (void)aero2::config::make_controller(config, n);  // a bad name fails here
  aero2::eval::EvaluationOptions options;
  options.threads = threads;
  std::vector<aero2::eval::ControllerEvaluation> results;
  {
    const py::gil_scoped_release release;
    results = aero2::eval::evaluate(config, names, options);
  }
  return evaluation_result(results, config);
}

py::tuple evaluate_python(const std::filesystem::path& config_path, const std::string& name,
                          py::object callable, double period_s) {
  const auto config = aero2::config::load_system_config(config_path);
  if (!(period_s > 0.0) || !std::isfinite(period_s)) throw py::value_error("period_s must be > 0");
  auto errors = std::make_shared<aero2::python::ErrorSlot>();
  const py::handle borrowed = callable;  // `callable` (this frame's reference) outlives the evaluation
  std::vector<aero2::eval::ControllerSource> sources{
      {name,
       [borrowed, period_s, name, errors] {
         return std::make_unique<aero2::python::PythonController>(borrowed, period_s, name, errors);
       },
       true}};
  // The loop refuses a period that is not a whole multiple of its base period (ctl::whole_ticks, the one
  // rule): checked before the runs, in the loop's words.
  if (aero2::ctl::whole_ticks(period_s, config.loop.base_period_s) == 0) {
    throw py::value_error("controller '" + name + "': period " + std::to_string(period_s) +
                          " s is not a whole multiple of the base period " +
                          std::to_string(config.loop.base_period_s) + " s");
  }
  std::vector<aero2::eval::ControllerEvaluation> results;
  {
    const py::gil_scoped_release release;
    aero2::eval::EvaluationOptions one_thread;
    one_thread.threads = 1;  // the callable holds the GIL: one run at a time
    results = aero2::eval::evaluate_controllers(config, sources, one_thread);
  }
  const std::string error = errors->text();
  if (!error.empty()) throw std::runtime_error("python controller " + error);
  return evaluation_result(results, config);
}

// Runs on reference profiles (evaluate(..., profiles=[...])): (profiles.json's text, {profile: {controller:
// arrays}}).
std::vector<aero2::eval::ProfileEvaluation> resolve_profiles(const aero2::config::SystemConfig& config,
                                                             const std::vector<std::string>& profiles) {
  std::vector<aero2::eval::ProfileEvaluation> out;
  for (const auto& arg : profiles) {
    aero2::eval::ProfileEvaluation p;
    p.profile = aero2::eval::resolve_profile(config, arg, &p.source);
    out.push_back(std::move(p));
  }
  return out;
}

py::tuple profile_result(const std::vector<aero2::eval::ProfileEvaluation>& results,
                         const aero2::config::SystemConfig& config) {
  py::dict runs;
  for (const auto& p : results) {
    py::dict per;
    for (const auto& r : p.runs) per[py::str(r.controller)] = run_arrays(r.result);
    runs[py::str(p.profile.name())] = per;
  }
  return py::make_tuple(aero2::eval::profiles_json(results, config), runs);
}

py::tuple evaluate_profiles_named(const std::filesystem::path& config_path,
                                  const std::vector<std::string>& names,
                                  const std::vector<std::string>& profiles, unsigned threads) {
  const auto config = aero2::config::load_system_config(config_path);
  for (const auto& n : names) (void)aero2::config::make_controller(config, n);  // a bad name fails here
  auto todo = resolve_profiles(config, profiles);
  aero2::eval::EvaluationOptions options;
  options.threads = threads;
  std::vector<aero2::eval::ProfileEvaluation> results;
  {
    const py::gil_scoped_release release;
    results = aero2::eval::evaluate_profiles(config, names, std::move(todo), options);
  }
  return profile_result(results, config);
}

py::tuple evaluate_profiles_python(const std::filesystem::path& config_path, const std::string& name,
                                   py::object callable, double period_s,
                                   const std::vector<std::string>& profiles) {
  const auto config = aero2::config::load_system_config(config_path);
  if (!(period_s > 0.0) || !std::isfinite(period_s)) throw py::value_error("period_s must be > 0");
  auto todo = resolve_profiles(config, profiles);
  auto errors = std::make_shared<aero2::python::ErrorSlot>();
  const py::handle borrowed = callable;  // `callable` (this frame's reference) outlives the evaluation
  std::vector<aero2::eval::ControllerSource> sources{
      {name,
       [borrowed, period_s, name, errors] {
         return std::make_unique<aero2::python::PythonController>(borrowed, period_s, name, errors);
       },
       true}};
  std::vector<aero2::eval::ProfileEvaluation> results;
  {
    const py::gil_scoped_release release;
    aero2::eval::EvaluationOptions one_thread;
    one_thread.threads = 1;  // the callable holds the GIL: one run at a time
    results = aero2::eval::evaluate_profiles(config, sources, std::move(todo), one_thread);
  }
  const std::string error = errors->text();
  if (!error.empty()) throw std::runtime_error("python controller " + error);
  return profile_result(results, config);
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() =
      "aero2's C++ core (simulated plant, PPO environment and policy, evaluation); use the aero2 package";

  // ConfigError (file:line:col: key: message) and PolicyError become these Python exceptions.
  py::register_exception<aero2::config::ConfigError>(m, "ConfigError", PyExc_ValueError);
  auto& policy_error = py::register_exception<aero2::ctl::PolicyError>(m, "PolicyError", PyExc_ValueError);
  py::register_exception<aero2::ctl::SafetensorsError>(m, "SafetensorsError", policy_error.ptr());

  py::class_<aero2::sim::PitchModel>(m, "PitchModel", "The identified linear model (paper §II-A)")
      .def(py::init<>())
      .def_readwrite("gravity", &aero2::sim::PitchModel::gravity, "d_S·m·g/J_p [1/s²]")
      .def_readwrite("damping", &aero2::sim::PitchModel::damping, "k_d/J_p [1/s]")
      .def_readwrite("input_gain", &aero2::sim::PitchModel::input_gain, "2·k_u [rad/(s²·V)]");

  py::class_<PlantParams>(m, "PlantParams", "sim_backend's plant: the model and every bench effect")
      .def(py::init<>())
      .def_readwrite("model", &PlantParams::model)
      .def_readwrite("voltage_limit", &PlantParams::voltage_limit, "|u| saturation [V]")
      .def_readwrite("encoder_counts_per_rev", &PlantParams::encoder_counts_per_rev)
      .def_readwrite("noise_std_rad", &PlantParams::noise_std_rad, "Gaussian noise before quantisation")
      .def_readwrite("imbalance", &PlantParams::imbalance, "constant angular acceleration [rad/s²]")
      .def_readwrite("stop_min_rad", &PlantParams::stop_min_rad)
      .def_readwrite("stop_max_rad", &PlantParams::stop_max_rad)
      .def_readwrite("stop_restitution", &PlantParams::stop_restitution)
      .def_readwrite("dead_zone_v", &PlantParams::dead_zone_v)
      .def_readwrite("max_substep_s", &PlantParams::max_substep_s, "RK4 sub-step bound [s]")
      .def_readwrite("seed", &PlantParams::seed, "noise seed");
  m.def(
      "plant_params_from_config",
      [](const std::filesystem::path& path) { return aero2::config::load_system_config(path).sim.plant; },
      py::arg("config_path"),
      "The plant: section of a system configuration (as aero2-eval and aero2d read it)");

  py::class_<SimPlant>(m, "Plant", "The simulated plant (sim_backend's SimPlant)")
      .def(py::init<const PlantParams&>(), py::arg("params") = PlantParams{})
      .def(
          "reset",
          [](SimPlant& p, double pitch, double rate, double offset) {
            p.reset(aero2::sim::PlantState{pitch, rate}, offset);
          },
          py::arg("pitch_rad") = 0.0, py::arg("rate_rad_s") = 0.0, py::arg("pitch_offset_rad") = 0.0,
          "Puts the beam at a state and re-seeds the noise; the encoder reads 0 at pitch_offset_rad")
      .def("advance", &SimPlant::advance, py::arg("u"), py::arg("dt"),
           "Advances dt seconds holding u volts (saturated, dead zone, RK4 sub-steps, stops)")
      .def("encoder_counts", &SimPlant::encoder_counts, "Encoder counts now (noise, then quantisation)")
      .def(
          "measured_pitch", [](SimPlant& p) { return p.counts_to_rad(p.encoder_counts()); },
          "The pitch the encoder reads now [rad] (one encoder read)")
      .def("counts_to_rad", &SimPlant::counts_to_rad)
      .def("acceleration", &SimPlant::acceleration, py::arg("pitch_rad"), py::arg("rate_rad_s"),
           py::arg("u_eff"))
      .def("thrust_voltage", &SimPlant::thrust_voltage, py::arg("u"))
      .def_property_readonly("pitch_rad", [](const SimPlant& p) { return p.state().pitch_rad; })
      .def_property_readonly("rate_rad_s", [](const SimPlant& p) { return p.state().rate_rad_s; })
      .def_property_readonly("time_s", &SimPlant::time)
      .def_property_readonly("params", &SimPlant::params);

  py::class_<EnvCore>(m, "_EnvCore")
      .def(py::init<const std::optional<std::filesystem::path>&, std::uint64_t>(), py::arg("train_config"),
           py::arg("seed"))
      .def("reset", &EnvCore::reset)
      .def("step",
           [](EnvCore& e, double action) {
             const auto r = e.step(action);
             py::dict info;
             info["abs_error_rad"] = r.abs_error_rad;
             info["reference_rad"] = r.reference_rad;
             info["pitch_rad"] = r.pitch_rad;
             info["true_pitch_rad"] = r.true_pitch_rad;
             info["true_rate_rad_s"] = r.true_rate_rad_s;
             info["action"] = e.last_action();
             info["voltage"] = e.options().action_scale_v * e.last_action();
             return py::make_tuple(r.reward, r.done, info);
           })
      .def("obs", [](const EnvCore& e) { return to_array(e.obs()); })
      .def("obs_f64", [](const EnvCore& e) { return to_array(e.env().observation_f64()); })
      .def("terminal", [](const EnvCore& e) { return to_array(e.terminal()); })
      .def("terminal_f64", [](const EnvCore& e) { return to_array(e.env().terminal_observation_f64()); })
      .def("reference_at", [](const EnvCore& e, std::uint64_t step) { return e.env().reference_at(step); })
      .def("true_state",
           [](const EnvCore& e) {
             const auto s = e.env().state();
             return py::make_tuple(s.pitch_rad, s.rate_rad_s);
           })
      .def_property_readonly("observation_terms",
                             [](const EnvCore& e) { return aero2::ctl::join_terms(e.options().observation); })
      .def_property_readonly("period_s", [](const EnvCore& e) { return e.options().period_s; })
      .def_property_readonly("action_low", [](const EnvCore& e) { return e.options().action_low; })
      .def_property_readonly("action_high", [](const EnvCore& e) { return e.options().action_high; })
      .def_property_readonly("action_scale_v", [](const EnvCore& e) { return e.options().action_scale_v; })
      .def_property_readonly("episode_steps", [](const EnvCore& e) { return e.options().episode_steps; })
      .def_property_readonly("plant", [](const EnvCore& e) { return e.options().plant; });

  py::class_<PpoPolicy, std::shared_ptr<PpoPolicy>>(m, "Policy",
                                                    "A frozen PPO policy file, loaded as the daemon loads it")
      .def(py::init([](const std::filesystem::path& path) {
             return std::make_shared<PpoPolicy>(PpoPolicy::load(path));
           }),
           py::arg("path"))
      .def_property_readonly("metadata", [](const PpoPolicy& p) { return p.metadata().entries; })
      .def_property_readonly(
          "observation", [](const PpoPolicy& p) { return aero2::ctl::join_terms(p.metadata().observation); })
      .def_property_readonly("observation_size", &PpoPolicy::observation_size)
      .def_property_readonly("period_s", [](const PpoPolicy& p) { return p.metadata().period_s; })
      .def_property_readonly("action_low", [](const PpoPolicy& p) { return p.metadata().action_low; })
      .def_property_readonly("action_high", [](const PpoPolicy& p) { return p.metadata().action_high; })
      .def_property_readonly("action_scale_v", [](const PpoPolicy& p) { return p.metadata().action_scale_v; })
      .def_property_readonly(
          "activation",
          [](const PpoPolicy& p) { return std::string(aero2::ctl::to_string(p.metadata().activation)); })
      .def_property_readonly("log_std", &PpoPolicy::log_std)
      .def_property_readonly("hidden_sizes",
                             [](const PpoPolicy& p) {
                               std::vector<std::size_t> w;
                               for (const auto& l : p.actor_hidden()) w.push_back(l.out);
                               return w;
                             })
      .def(
          "mean_action",
          [](const PpoPolicy& p, const Array& obs) {
            return policy_apply(p, obs, [&](auto o, auto ws) { return p.mean_action(o, ws); });
          },
          py::arg("obs"), "The Gaussian's mean (action units), in double precision as the controller runs it")
      .def(
          "action",
          [](const PpoPolicy& p, const Array& obs) {
            return policy_apply(p, obs, [&](auto o, auto ws) {
              return std::clamp(p.mean_action(o, ws), p.metadata().action_low, p.metadata().action_high);
            });
          },
          py::arg("obs"), "The deterministic action clip(mean, low, high) in action units")
      .def(
          "voltage",
          [](const PpoPolicy& p, const Array& obs) {
            return policy_apply(p, obs, [&](auto o, auto ws) { return p.voltage(o, ws); });
          },
          py::arg("obs"), "The deterministic action in volts (what the ppo controller commands)");

  py::class_<aero2::ctl::ControlInput>(m, "ControlInput", "What the loop gives a controller each update")
      .def(py::init<>())
      .def_readwrite("time_s", &aero2::ctl::ControlInput::time_s)
      .def_readwrite("reference_rad", &aero2::ctl::ControlInput::reference_rad)
      .def_readwrite("pitch_rad", &aero2::ctl::ControlInput::pitch_rad, "measured (quantised)")
      .def_readwrite("pitch_rate_rad_s", &aero2::ctl::ControlInput::pitch_rate_rad_s, "NaN on the sim")
      .def_readwrite("applied_voltage", &aero2::ctl::ControlInput::applied_voltage, "last tick's command [V]")
      .def("__repr__", [](const aero2::ctl::ControlInput& in) {
        return "ControlInput(time_s=" + std::to_string(in.time_s) +
               ", reference_rad=" + std::to_string(in.reference_rad) +
               ", pitch_rad=" + std::to_string(in.pitch_rad) + ")";
      });

  m.def("_evaluate_named", &evaluate_named, py::arg("config_path"), py::arg("names"), py::arg("threads"));
  m.def("_evaluate_profiles_named", &evaluate_profiles_named, py::arg("config_path"), py::arg("names"),
        py::arg("profiles"), py::arg("threads"));
  m.def("_evaluate_profiles_python", &evaluate_profiles_python, py::arg("config_path"), py::arg("name"),
        py::arg("callable"), py::arg("period_s"), py::arg("profiles"));
  m.def("_evaluate_python", &evaluate_python, py::arg("config_path"), py::arg("name"), py::arg("callable"),
        py::arg("period_s"));
  m.def("_controller_names", &aero2::config::controller_names);
}
