// The whole configuration of one aero2 process (aero2-eval, aero2d, aero2-train), read and checked at once
// at start-up, and the factories that build the HAL backend and the controllers from it.
//
// Every section of the file is parsed here, also those the current process will not use, so an error
// anywhere in the file is found before anything is powered. Not real-time safe.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "aero2/can/can_params.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/controllers/plugin.hpp"
#include "aero2/hal/aero2_params.hpp"
#include "aero2/hal/backend.hpp"
#include "aero2/hal/sim_backend.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/sim/plant_model.hpp"
#include "aero2/system/daemon_config.hpp"

namespace aero2::config {

struct SystemConfig {
  std::filesystem::path file;
  sim::PitchModel model;  // the identified model the controllers are designed on
  rt::LoopConfig loop;
  std::string backend = "sim";  // sim | aero2 | can
  hal::SimBackendParams sim;
  hal::CanParams can;  // `can:` (a plant or I/O node on a CAN bus, docs/can.md); parsed whatever the backend
  hal::Aero2Params aero2;  // `aero2:` (the physical bench); parsed also when another backend is selected
  std::string controller = "lqi";  // selected at start
  // Every registered controller's parsed section, by controller name (controllers.NAME, and `identification:`
  // for identify): what each plug-in's parser made of it (plugin.hpp). A controller whose optional section is
  // absent (ppo, external) has none.
  ctl::ControllerSections controllers;
  daemon::DaemonParams daemon;     // rt:, telemetry:, control_socket:, record:, daemon: (docs/daemon.md)
  std::string log_level = "info";  // log.level (docs/configuration.md); a program's --log-level overrides it

  // The loop's facts every controller is designed against (model:, loop:, rt.priority), from the fields
  // above.
  ctl::LoopFacts facts() const {
    return {model, loop.base_period_s, loop.voltage_limit, loop.pitch_limit_rad, daemon.rt.priority};
  }
  // One controller's section as its plug-in's type, e.g. section<ctl::MpcParams>("mpc"). Throws
  // std::logic_error when it is absent or of another type; optional_section() returns null when absent.
  template <class P>
  const P& section(std::string_view name) const {
    return controllers.get<P>(name);
  }
  template <class P>
  const P* optional_section(std::string_view name) const {
    return controllers.find<P>(name);
  }
  // Changes one setting of a parsed section (a test, a program that varies one setting): edit(P&) on a copy,
  // which then replaces the section. No check runs again: the caller keeps the values valid.
  template <class P, class Edit>
  void edit_section(std::string_view name, Edit&& edit) {
    P copy = section<P>(name);
    edit(copy);
    controllers.put(std::string(name), std::move(copy));
  }
};

// `log:` of a configuration file: log.level, one of aero2::log::level_names() (default info). Also used by
// the trainer's configuration.
std::string parse_log_level(const ConfigNode& root);

// Reads and checks a configuration file. Throws ConfigError (file:line:column: key: message).
SystemConfig load_system_config(const std::filesystem::path& file);
// The same from text, for tests.
SystemConfig load_system_config_string(std::string_view text, const std::filesystem::path& pretend_file);

// Names of the controllers this build can make, in the order of the paper's table (experiments, which
// are no tracking controllers, left out: controller_registry.hpp).
std::vector<std::string> controller_names();
// Whether the file configures controller `name`: lqi, mpc and fast always (their defaults are the paper's),
// ppo only with a policy file. "all" in aero2-eval and the daemon's selectable set mean the configured ones.
bool controller_configured(const SystemConfig& config, std::string_view name);
// Whether controller `name`, as `config` sets it up, solves through a process-wide serialised solver (MPC
// when Ipopt uses MUMPS, which is not thread-safe, mpc_solver.cpp). Callers running many instances in
// parallel keep those on one thread.
bool controller_solver_serialised(const SystemConfig& config, std::string_view name);
// Whether controller `name` runs one instance at a time on the machine (the external controller's socket):
// its runs go one after the other, in threads or in processes alike.
bool controller_one_instance(std::string_view name);
// Whether controller `name` solves an optimisation problem every update (its runs are scheduled first).
bool controller_costly(std::string_view name);

std::unique_ptr<hal::Backend> make_backend(const SystemConfig& config);
// A simulated-plant backend regardless of `backend:` (evaluation and training always use the model).
std::unique_ptr<hal::Backend> make_sim_backend(const SystemConfig& config);
// Throws ConfigError for an unknown name or a synthesis failure.
std::unique_ptr<ctl::Controller> make_controller(const SystemConfig& config, std::string_view name);

}  // namespace aero2::config
