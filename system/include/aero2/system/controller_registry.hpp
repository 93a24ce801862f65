// The controllers a process can run, by name, and the one builder of a controller set that aero2-eval and
// aero2d share (docs/controllers.md, "The registry" and "Adding a controller").
//
// An entry is a controller's plug-in (ctl::ControllerPlugin,
// controllers/include/aero2/controllers/plugin.hpp): its name — the `controller:` key, aero2-eval
// --controller, the control socket's `select` — its section's parser and schema, and its factory. The
// built-in plug-ins come from the aero2_controller() lines of controllers/CMakeLists.txt
// (system/CMakeLists.txt generates the list); register_controller() adds one at run time (a test's
// controller, aero2-eval --policy) before the configuration is read.
//
// Not real-time safe (allocates, locks): used while a process is configured, before anything is activated.
#pragma once

#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/plugin.hpp"

namespace aero2::config {

struct SystemConfig;

// Every registered controller, built-in ones first in the order of the paper's table. Thread-safe.
std::vector<ctl::ControllerPlugin> registered_controllers();
std::optional<ctl::ControllerPlugin> find_controller(std::string_view name);
// Adds a controller. Throws std::invalid_argument for an empty or already registered name, or without make.
void register_controller(ctl::ControllerPlugin plugin);
// Removes a controller registered at run time (a test that registered one); false when there was none.
bool unregister_controller(std::string_view name);

// Whether `settings` (null: its section is absent) configure `plugin`.
bool plugin_configured(const ctl::ControllerPlugin& plugin, const ctl::ControllerSettings* settings);

// controller_names(), controller_configured(), controller_solver_serialised() and make_controller(), declared
// in system_config.hpp, are defined over this registry (controller_registry.cpp).

// Which controllers a set holds.
struct ControllerChoice {
  // A registered name, or "all": every configured controller in registry order.
  std::string which = "all";
  // With "all": this controller is in the set even when not configured, and must build (aero2d's selected
  // controller). Empty: none.
  std::string required;
  // With "all": a controller other than `required` that fails to build is left out (and listed with its
  // reason) instead of failing the whole set (aero2d serves what it can; aero2-eval wants every one).
  bool skip_failures = false;
  // With "all": the experiments are in the set too (aero2d, whose `identify` command runs one).
  bool experiments = false;

  // Just the named controller (or every configured one for "all"), each of which must build.
  static ControllerChoice named(std::string which) { return {std::move(which), {}, false, false}; }
};

// Controllers made for one loop, each prepared for `mode`, in slot order.
struct ControllerSet {
  struct Left {
    std::string name;
    std::string reason;   // "not configured" or the build error
    bool failed = false;  // configured, but it did not build (aero2d warns)
  };
  std::vector<std::string> names;
  std::vector<std::unique_ptr<ctl::Controller>> controllers;
  std::vector<ctl::Controller*> slots;  // the same controllers, as rt::ControlLoop takes them
  std::vector<Left> left_out;           // registered, not in the set

  std::optional<std::size_t> slot_of(std::string_view name) const;
};

// Throws ConfigError for an unknown name or a controller that must build and does not.
ControllerSet build_controller_set(const SystemConfig& config, const ControllerChoice& choice,
                                   ctl::ExecutionMode mode);

}  // namespace aero2::config
