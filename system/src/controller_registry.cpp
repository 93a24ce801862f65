#include "aero2/system/controller_registry.hpp"

#include <algorithm>
#include <mutex>
#include <stdexcept>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/identification_controller.hpp"
#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::config {

namespace {

// The built-in controllers, in the order of the paper's table (Schäfer et al., Table I) and then the ones
// beyond it. Adding a controller: its class in controllers/, and one line here (docs/controllers.md).
std::vector<ControllerEntry> builtin_controllers() {
  using ctl::Controller;
  return {
      {"lqi",
       "LQI state feedback with integral action, 2 ms (docs/lqi.md)",
       [](const SystemConfig& c) -> std::unique_ptr<Controller> {
         return std::make_unique<ctl::LqiController>(c.lqi);
       },
       {},
       {},
       false},
      {"mpc",
       "linear MPC on Ipopt, 20 ms; NMPC with controllers.mpc.model: nonlinear (docs/mpc.md)",
       [](const SystemConfig& c) -> std::unique_ptr<Controller> {
         return std::make_unique<ctl::MpcController>(c.mpc);
       },
       {},
       // Ipopt itself keeps no shared state (3.11 made its global tag counter thread-local); MUMPS does.
       [](const SystemConfig& c) { return ctl::kkt_solver_for(c.mpc) == ctl::KktSolver::mumps; },
       true},
      {"ppo",
       "PPO policy network, 100 ms; needs controllers.ppo.policy (docs/ppo.md)",
       [](const SystemConfig& c) -> std::unique_ptr<Controller> {
         if (!c.ppo.load_error.empty()) throw ConfigError(c.ppo.load_error);
         if (!c.ppo.policy) {
           throw ConfigError(c.file.string() + ": controllers.ppo: not configured (needs policy: FILE)");
         }
         return std::make_unique<ctl::PpoController>(c.ppo);
       },
       [](const SystemConfig& c) { return c.ppo.policy != nullptr || !c.ppo.load_error.empty(); },
       {},
       false},
      {"fast",
       "near-time-optimal tracking, beyond the paper (docs/fast.md)",
       [](const SystemConfig& c) -> std::unique_ptr<Controller> {
         return std::make_unique<ctl::FastTrackingController>(c.fast);
       },
       {},
       {},
       false},
      // external: one socket path per configuration, so one instance at a time on the machine (a second
      // would replace the first one's socket): one_instance, which separate processes do not lift.
      {"external",
       "a controller in another process, any language, over a Unix socket (docs/external.md)",
       [](const SystemConfig& c) -> std::unique_ptr<Controller> {
         if (!c.external) {
           throw ConfigError(c.file.string() + ": controllers.external: not configured (needs socket: PATH)");
         }
         return std::make_unique<ctl::ExternalController>(*c.external);
       },
       [](const SystemConfig& c) { return c.external.has_value(); },
       {},
       false,
       true},
      // identify: the identification experiment, started by aero2d's `identify` command only.
      {"identify",
       "the identification experiment: plays an identification.plans entry (docs/daemon.md)",
       [](const SystemConfig& c) -> std::unique_ptr<Controller> {
         return std::make_unique<ctl::IdentificationController>(c.identification, c.lqi,
                                                                c.loop.base_period_s);
       },
       {},
       {},
       false,
       false,
       true},
  };
}

struct Registry {
  std::mutex mutex;
  std::vector<ControllerEntry> entries = builtin_controllers();
  std::size_t builtins = entries.size();
};

Registry& registry() {
  static Registry r;
  return r;
}

bool is_configured(const ControllerEntry& e, const SystemConfig& config) {
  return !e.configured || e.configured(config);
}

std::string name_list(const std::vector<ControllerEntry>& entries) {
  std::string list;
  for (const auto& e : entries) {
    if (!e.experiment) list += (list.empty() ? "" : ", ") + e.name;
  }
  return list;
}

// make_controller's error reporting for one entry: a design failure names the controller's section.
std::unique_ptr<ctl::Controller> make(const ControllerEntry& e, const SystemConfig& config) {
  try {
    return e.make(config);
  } catch (const ctl::DesignError& err) {
    throw ConfigError(config.file.string() + ": controllers." + e.name + ": " + err.what());
  }
}

ControllerEntry entry_or_throw(const SystemConfig& config, std::string_view name) {
  auto e = find_controller(name);
  if (!e) {
    throw ConfigError(config.file.string() + ": controller: unknown controller '" + std::string(name) +
                      "' (registered: " + name_list(registered_controllers()) + ")");
  }
  return std::move(*e);
}

}  // namespace

std::vector<ControllerEntry> registered_controllers() {
  auto& r = registry();
  const std::lock_guard lock(r.mutex);
  return r.entries;
}

std::optional<ControllerEntry> find_controller(std::string_view name) {
  auto& r = registry();
  const std::lock_guard lock(r.mutex);
  for (const auto& e : r.entries) {
    if (e.name == name) return e;
  }
  return std::nullopt;
}

void register_controller(ControllerEntry entry) {
  if (entry.name.empty() || entry.name == "all" || !entry.make) {
    throw std::invalid_argument("register_controller: a controller needs a name (not 'all') and a factory");
  }
  auto& r = registry();
  const std::lock_guard lock(r.mutex);
  for (const auto& e : r.entries) {
    if (e.name == entry.name)
      throw std::invalid_argument("register_controller: '" + entry.name + "' is already registered");
  }
  r.entries.push_back(std::move(entry));
}

bool unregister_controller(std::string_view name) {
  auto& r = registry();
  const std::lock_guard lock(r.mutex);
  const auto first_added = r.entries.begin() + static_cast<std::ptrdiff_t>(r.builtins);
  const auto it =
      std::find_if(first_added, r.entries.end(), [&](const ControllerEntry& e) { return e.name == name; });
  if (it == r.entries.end()) return false;
  r.entries.erase(it);
  return true;
}

std::optional<std::size_t> ControllerSet::slot_of(std::string_view name) const {
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (names[i] == name) return i;
  }
  return std::nullopt;
}

ControllerSet build_controller_set(const SystemConfig& config, const ControllerChoice& choice,
                                   ctl::ExecutionMode mode) {
  ControllerSet set;
  auto add = [&](const ControllerEntry& e) {
    auto c = make(e, config);
    c->prepare(mode);
    set.names.push_back(e.name);
    set.slots.push_back(c.get());
    set.controllers.push_back(std::move(c));
  };
  if (choice.which != "all") {
    add(entry_or_throw(config, choice.which));
    return set;
  }
  if (!choice.required.empty()) (void)entry_or_throw(config, choice.required);
  for (const auto& e : registered_controllers()) {
    // An experiment is no tracking controller: not "left out" of a set that has no place for it.
    if (e.experiment && !choice.experiments) continue;
    if (e.name != choice.required && !is_configured(e, config)) {
      set.left_out.push_back({e.name, "not configured", false});
      continue;
    }
    try {
      add(e);
    } catch (const ConfigError&) {
      throw;  // a configuration error (a policy file not found) stops every program before anything runs
    } catch (const std::exception& err) {
      if (!choice.skip_failures || e.name == choice.required) throw;
      set.left_out.push_back({e.name, err.what(), true});
    }
  }
  return set;
}

// The per-name queries of system_config.hpp, over the registry.

std::vector<std::string> controller_names() {
  std::vector<std::string> names;
  for (const auto& e : registered_controllers()) {
    if (!e.experiment) names.push_back(e.name);
  }
  return names;
}

bool controller_configured(const SystemConfig& config, std::string_view name) {
  const auto e = find_controller(name);
  return e && is_configured(*e, config);
}

bool controller_solver_serialised(const SystemConfig& config, std::string_view name) {
  const auto e = find_controller(name);
  return e && e->solver_serialised && e->solver_serialised(config);
}

bool controller_one_instance(std::string_view name) {
  const auto e = find_controller(name);
  return e && e->one_instance;
}

bool controller_costly(std::string_view name) {
  const auto e = find_controller(name);
  return e && e->costly;
}

std::unique_ptr<ctl::Controller> make_controller(const SystemConfig& config, std::string_view name) {
  return make(entry_or_throw(config, name), config);
}

}  // namespace aero2::config
