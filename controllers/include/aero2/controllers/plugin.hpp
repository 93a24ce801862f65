// A controller as a plug-in (docs/controllers.md "Adding a controller"): one ControllerPlugin per controller,
// returned by the function `ctl::NAME_plugin()` of its folder, owns everything the rest of the program needs
// to know about it — its name and flags, its YAML section (schema, strict parsing with file:line:key) and
// the factory that builds it from its parsed settings and the loop's facts (loop_facts.hpp).
//
// The settings are type-erased (ControllerSettings); a plug-in's functions are written over its own type P
// with parser<P>(), factory<P>() and query<P>(), and a program that needs one typed section asks
// ControllerSections::get<P>(name) (SystemConfig::section<P>()).
//
// Not real-time safe: all of it runs while a process is configured, before anything is activated.
#pragma once

#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"

namespace aero2::ctl {

// One controller's parsed section, type-erased. SettingsOf<P> holds the plug-in's own type.
struct ControllerSettings {
  virtual ~ControllerSettings() = default;
};

template <class P>
struct SettingsOf final : ControllerSettings {
  explicit SettingsOf(P p) : params(std::move(p)) {}
  P params;
};

// The parsed controller sections of one configuration, by controller name, in registry order. A controller
// whose optional section is absent has none.
class ControllerSections {
 public:
  void put(std::string name, std::shared_ptr<const ControllerSettings> settings) {
    for (auto& [n, s] : sections_) {
      if (n == name) {
        s = std::move(settings);
        return;
      }
    }
    sections_.emplace_back(std::move(name), std::move(settings));
  }
  template <class P>
  void put(std::string name, P params) {
    put(std::move(name),
        std::shared_ptr<const ControllerSettings>(std::make_shared<const SettingsOf<P>>(std::move(params))));
  }
  // Null when `name` has no section (not configured, or no such controller).
  const ControllerSettings* find(std::string_view name) const {
    for (const auto& [n, s] : sections_) {
      if (n == name) return s.get();
    }
    return nullptr;
  }
  // The section as its plug-in's type; null when absent. Throws std::logic_error when it is another type.
  template <class P>
  const P* find(std::string_view name) const {
    const ControllerSettings* s = find(name);
    if (s == nullptr) return nullptr;
    const auto* typed = dynamic_cast<const SettingsOf<P>*>(s);
    if (typed == nullptr)
      throw std::logic_error("controller section '" + std::string(name) + "' is not of the type asked for");
    return &typed->params;
  }
  // The same, for a section that must be there: throws std::logic_error when it is absent.
  template <class P>
  const P& get(std::string_view name) const {
    const P* p = find<P>(name);
    if (p == nullptr) throw std::logic_error("no controller section '" + std::string(name) + "'");
    return *p;
  }

 private:
  std::vector<std::pair<std::string, std::shared_ptr<const ControllerSettings>>> sections_;
};

// One key of a controller's section, as its docs table lists it (tests/test_controller_plugins.cpp checks
// the table against this). Nested keys are dotted (`solver.max_iter`).
struct SchemaKey {
  SchemaKey(std::string key_, std::string type_, std::string default_value_, std::string meaning_,
            bool derived_ = false, std::string example_ = {})
      : key(std::move(key_)),
        type(std::move(type_)),
        default_value(std::move(default_value_)),
        meaning(std::move(meaning_)),
        derived(derived_),
        example(std::move(example_)) {}

  std::string key;
  std::string type;  // and range: "number [0.1, 1000]", "3 numbers", "observer | filtered_derivative"
  std::string default_value;  // as the docs write it: "2", "[10, 1, 100]", "observer"; "—" for required
  std::string meaning;        // one line
  // The default is not a YAML value but a description ("loop.voltage_limit", "off", "—"): writing it in a
  // file would not mean the default.
  bool derived = false;
  // A value the parser accepts, for a key whose default is derived or that is required (the schema test
  // writes it); empty: default_value.
  std::string example;
};

struct ControllerPlugin {
  std::string name;         // lower case, as the configuration and the protocol spell it
  std::string description;  // one line: what the controller is and where it is documented
  // Its section's path in the file: "controllers.NAME" when empty, or a top-level key ("identification").
  std::string section;
  // An absent section leaves the controller unconfigured (ppo needs a policy file, external a socket);
  // otherwise an absent section is parsed as empty (every key has its default).
  bool optional_section = false;
  // What an absent optional section lacks, for the error: "policy: FILE".
  std::string needs;
  // Where its keys table is: a docs file (relative to the repository) and the heading above the table.
  std::string doc_file;
  std::string doc_heading;
  std::vector<SchemaKey> schema;

  // Solves an optimisation problem every update (MPC): schedulers start its runs first.
  bool costly = false;
  // One instance at a time on the whole machine, whatever the process (the external controller: one socket
  // path per configuration, which a second instance would replace): its runs go one after the other.
  bool one_instance = false;
  // An experiment, not a tracking controller (identify): left out of controller_names() (so `controller:`
  // cannot name it), of aero2-eval's "all" and of every set that does not ask for experiments.
  bool experiment = false;
  // Built only when asked for by name (aero2-eval --controller NAME, its --references table, `controller:`):
  // left out of "all", so that the paper's set and its numbers stay what they are (preview: it plans an
  // optimal-control problem before every run, seconds of CPU).
  bool opt_in = false;

  // Reads the section strictly (ConfigNode: file:line:key errors); `parsed` holds the sections of the
  // controllers registered before this one (external and identify take controllers.lqi's design as their
  // fallback). Empty: the controller has no section (a test's or a program's run-time entry).
  std::function<std::shared_ptr<const ControllerSettings>(
      const config::ConfigNode& section, const LoopFacts& facts, const ControllerSections& parsed)>
      parse;
  // Builds the controller. `settings` is null only for a plug-in without parse. May throw
  // config::ConfigError, or DesignError, which the registry reports as a ConfigError naming the section.
  std::function<std::unique_ptr<Controller>(const ControllerSettings* settings, const LoopFacts& facts)> make;
  // Whether these settings configure it; empty: whenever it has settings (or no parse at all).
  std::function<bool(const ControllerSettings&)> configured;
  // Throws what building it would (a policy file not found), for the selected controller at start-up.
  std::function<void(const ControllerSettings&)> check_selected;
  // Whether, so configured, it solves through a process-wide serialised solver (MPC on MUMPS): callers that
  // run many instances in parallel keep those on one thread. Empty: never.
  std::function<bool(const ControllerSettings&)> solver_serialised;
  // Its update period, for the whole-multiple check with file, line and key (loop_facts.hpp). Empty: it
  // runs every base tick.
  std::function<double(const ControllerSettings&)> period_s;

  // The YAML path of its section.
  std::string section_path() const { return section.empty() ? "controllers." + name : section; }
};

// The typed helpers a plug-in writes its functions with (P: its settings type).
template <class P>
const P& settings_of(const ControllerSettings& s) {
  return dynamic_cast<const SettingsOf<P>&>(s).params;
}

template <class P, class F>
auto parser(F f) {
  return [f = std::move(f)](const config::ConfigNode& section, const LoopFacts& facts,
                            const ControllerSections& parsed) -> std::shared_ptr<const ControllerSettings> {
    return std::make_shared<const SettingsOf<P>>(f(section, facts, parsed));
  };
}

template <class P, class F>
auto factory(F f) {
  return
      [f = std::move(f)](const ControllerSettings* s, const LoopFacts& facts) -> std::unique_ptr<Controller> {
        if (s == nullptr) throw std::logic_error("controller factory called without its settings");
        return f(settings_of<P>(*s), facts);
      };
}

template <class P, class F>
auto query(F f) {
  return [f = std::move(f)](const ControllerSettings& s) { return f(settings_of<P>(s)); };
}

}  // namespace aero2::ctl
