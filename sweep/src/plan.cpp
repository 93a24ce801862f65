#include "aero2/sweep/plan.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include "aero2/config/config_node.hpp"
#include "aero2/sweep/runner.hpp"
#include "aero2/system/daemon_config.hpp"
#include "aero2/system/profile_file.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::sweep {

namespace {

namespace fs = std::filesystem;
using config::ConfigError;
using config::ConfigNode;

// A key is dotted segments, none empty: "plant.imbalance", "controllers.lqi.Q.2".
std::vector<std::string> segments(const std::string& key) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : key) {
    if (c == '.') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

bool valid_key(const std::string& key) {
  for (const auto& s : segments(key))
    if (s.empty()) return false;
  return true;
}

void check_key(const ConfigNode& node, const std::string& key) {
  if (!valid_key(key)) node.fail(key, "a sweep key is a dotted configuration path such as plant.imbalance");
  if (const auto why = unwritable_reason(key); !why.empty())
    node.fail(key, "the key has " + why + ": it cannot be written into the variant's header comment");
}

// A value goes into the variant's header comment (`# aero2-sweep task-0003: key=value`) as written: a line
// break there would end the comment and make the rest of the value YAML of the variant (issue 30).
void check_value(const ConfigNode& node, const std::string& key, const std::string& value) {
  if (const auto why = unwritable_reason(value); !why.empty())
    node.fail(key, "a value has " + why + ": it cannot be written into the variant's header comment");
}

// Where the sweep file writes `key` under `node`: "FILE:LINE:COLUMN: section.key", the head of the error
// node.fail() raises there (the one place that knows a key's position).
std::string where_written(const ConfigNode& node, const std::string& key) {
  try {
    node.fail(key, "");
  } catch (const ConfigError& e) {
    const std::string text = e.what();
    return text.substr(0, text.size() - 2);  // without the ": " before the empty message
  }
  return {};
}

// A ConfigError's text about `file` split into its parts: "FILE[:LINE:COLUMN]: KEY: REASON". The text may
// hold it after a prefix (aero2-train --check's last line). nullopt when no such part is there.
struct LocatedError {
  std::string where;  // FILE[:LINE:COLUMN]
  std::string key;    // dotted
  std::string reason;
};
std::optional<LocatedError> split_error(const std::string& text, const std::string& file) {
  for (auto at = text.find(file + ":"); at != std::string::npos; at = text.find(file + ":", at + 1)) {
    std::size_t i = at + file.size();
    const auto digits = [&] {
      const std::size_t from = i;
      while (i < text.size() && text[i] >= '0' && text[i] <= '9') ++i;
      return i > from;
    };
    const std::size_t after_file = i;
    if (!(text[i] == ':' && (++i, digits()) && i < text.size() && text[i] == ':' && (++i, digits()))) {
      i = after_file;  // no line and column
    }
    if (text.compare(i, 2, ": ") != 0) continue;
    const std::size_t key_from = i + 2;
    const std::size_t key_end = text.find(": ", key_from);
    if (key_end == std::string::npos || key_end == key_from) continue;
    const std::string key = text.substr(key_from, key_end - key_from);
    if (key.find(' ') != std::string::npos) continue;
    return LocatedError{text.substr(at, i - at), key, text.substr(key_end + 2)};
  }
  return std::nullopt;
}

// Whether an error about configuration key `error_key` is about swept key `key`: the same key, a key inside
// it (a swept mapping), or a mapping on its way (a swept key that made a mapping the configuration lacks).
bool same_branch(const std::string& error_key, const std::string& key) {
  const auto under = [](const std::string& a, const std::string& b) {
    return a.size() > b.size() && a.compare(0, b.size(), b) == 0 && a[b.size()] == '.';
  };
  return error_key == key || under(error_key, key) || under(key, error_key);
}

// "task-0003: plant.imbalance=0.5, loop.pitch_limit_deg=30", the variant's name and its swept values.
std::string variant_context(const Plan& plan, const Task& task) {
  std::string values;
  for (std::size_t k = 0; k < plan.keys.size(); ++k)
    values += (k ? ", " : "") + plan.keys[k] + "=" + task.values[k];
  return task_name(task.index) + (values.empty() ? "" : ": " + values);
}

// The error a variant's check raised (`text`, naming `variant`), reported where the cause is written: at
// the sweep file's line of the swept (or set) key the error is about, the variant named as context; else,
// when the base configuration alone fails on the same key, at the base file's line; else as it was, with
// the variant's values as context.
std::string locate_variant_error(const SweepSpec& spec, const Plan& plan, const Task& task,
                                 const fs::path& variant, const std::string& text) {
  const auto err = split_error(text, variant.string());
  const std::string context = variant_context(plan, task);
  if (!err) return text + " (" + context + ")";
  // The last writer of a key wins in the variant (grid or random over set), so it is looked up first.
  for (auto it = spec.key_where.rbegin(); it != spec.key_where.rend(); ++it)
    if (same_branch(err->key, it->first))
      return it->second + ": " + err->reason + " (in " + context + "; " + err->where + ")";
  if (!spec.train) {
    try {
      (void)config::load_system_config(spec.base);
    } catch (const ConfigError& e) {
      const auto in_base = split_error(e.what(), spec.base.string());
      if (in_base && in_base->key == err->key)
        return std::string(e.what()) + " (the base configuration of " + spec.file.string() + ")";
    }
  }
  return text + " (" + context + ")";
}

// SplitMix64 (Steele, Lea, Flood 2014): a fixed, portable stream, unlike the standard distributions whose
// output is implementation-defined. 53 bits make a double in [0, 1).
struct SplitMix64 {
  std::uint64_t state;
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  double unit() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
};

void write_text_atomically(const fs::path& path, const std::string& text) {
  fs::path tmp = path;
  tmp += ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(tmp.string() + ": cannot open for writing");
    out << text;
    if (!out.flush()) throw std::runtime_error(tmp.string() + ": write failed");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) throw std::runtime_error(path.string() + ": cannot rename into place: " + ec.message());
}

// Relative file paths in the base configuration (controllers.ppo.policy: ../policies/x.safetensors) name
// files beside the base; the variant lives elsewhere, so each string that names an existing file there is
// made absolute. Anything else is left as written.
void absolutise_paths(YAML::Node node, const fs::path& base_dir) {
  if (node.IsMap()) {
    for (auto kv : node) absolutise_paths(kv.second, base_dir);
  } else if (node.IsSequence()) {
    for (auto e : node) absolutise_paths(e, base_dir);
  } else if (node.IsScalar()) {
    const std::string& s = node.Scalar();
    if (s.empty() || s.find('/') == std::string::npos || fs::path(s).is_absolute()) return;
    std::error_code ec;
    const fs::path candidate = base_dir / s;
    if (fs::is_regular_file(candidate, ec)) node = fs::weakly_canonical(candidate, ec).string();
  }
}

bool is_index(const std::string& s) {
  if (s.empty() || s.size() > 6) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  return true;
}

// Sets root[key] = value along the dotted key, creating missing mappings; a numeric segment indexes a list.
void set_key(YAML::Node root, const std::string& key, const std::string& value, const std::string& where) {
  const auto segs = segments(key);
  YAML::Node cur;
  cur.reset(root);
  for (std::size_t i = 0; i < segs.size(); ++i) {
    const std::string& seg = segs[i];
    const bool last = i + 1 == segs.size();
    YAML::Node next;
    if (cur.IsSequence()) {
      if (!is_index(seg) || std::stoul(seg) >= cur.size())
        throw ConfigError(where + ": " + key + ": '" + seg + "' is not an index of the list (" +
                          std::to_string(cur.size()) + " elements) in the base configuration");
      next.reset(cur[std::stoul(seg)]);
    } else if (cur.IsMap() || cur.IsNull()) {
      next.reset(cur[seg]);
    } else {
      throw ConfigError(where + ": " + key + ": '" + segs[i - 1] +
                        "' is a value in the base configuration, not a mapping");
    }
    if (last) {
      next = value;
    } else {
      // A mapping the base does not have (environment.reward.overshoot over `environment: {episode_s: 20}`)
      // is created, as a key of it would be.
      if (!next.IsDefined() || next.IsNull()) next = YAML::Node(YAML::NodeType::Map);
      cur.reset(next);
    }
  }
}

// Emits node as the base wrote it: flow or block collections as loaded, and a scalar that was quoted there
// (tag "!", e.g. mode: "0660") quoted again, so that it still reads as a string.
void emit(YAML::Emitter& out, const YAML::Node& node) {
  if (node.IsMap()) {
    if (node.Style() == YAML::EmitterStyle::Flow) out << YAML::Flow;
    out << YAML::BeginMap;
    for (const auto& kv : node) {
      out << YAML::Key;
      emit(out, kv.first);
      out << YAML::Value;
      emit(out, kv.second);
    }
    out << YAML::EndMap;
  } else if (node.IsSequence()) {
    if (node.Style() == YAML::EmitterStyle::Flow) out << YAML::Flow;
    out << YAML::BeginSeq;
    for (const auto& e : node) emit(out, e);
    out << YAML::EndSeq;
  } else if (node.IsScalar()) {
    if (node.Tag() == "!") out << YAML::DoubleQuoted;
    out << node.Scalar();
  } else {
    out << YAML::Null;
  }
}

bool is_whole(const std::string& s) {
  if (s.empty() || s.size() > 18) return false;
  return std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

// aero2-train --check on the variant with the task's own arguments: the trainer's strict reader, run where
// the tasks will run it (the sweep does not link the trainer). Its error (file:line: key: why) becomes ours.
void check_training_variant(const fs::path& train_program, const fs::path& variant, const TrainArguments& a,
                            const fs::path& task_folder) {
  fs::path log = variant;
  log += ".check.log";
  const int rc =
      spawn_and_wait({train_program.string(), "--check", "--config", variant.string(), "--steps", a.steps,
                      "--seed", a.seed, "--out", (task_folder / "policy.safetensors").string()},
                     log);
  const std::string text = read_text(log);
  std::error_code ec;
  fs::remove(log, ec);
  if (rc == 0) return;
  const std::string why = train_program.filename().string() + " --check on " + variant.string() + " (exit " +
                          std::to_string(rc) + "): " + last_line(text);
  if (rc == 2) throw ConfigError(why);
  throw std::runtime_error(why);
}

}  // namespace

std::string unwritable_reason(std::string_view text) {
  const auto at = [](std::size_t i) { return " at byte " + std::to_string(i); };
  const auto code = [](unsigned cp) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "U+%04X", cp);
    return std::string(buf);
  };
  for (std::size_t i = 0; i < text.size(); ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    unsigned cp = 0x110000;  // none
    if (c < 0x20 || c == 0x7F) {
      cp = c;
    } else if (c == 0xC2 && i + 1 < text.size()) {  // U+0080..U+009F, the C1 controls (NEL is U+0085)
      const auto d = static_cast<unsigned char>(text[i + 1]);
      if (d >= 0x80 && d <= 0x9F) cp = d;
    } else if (c == 0xE2 && i + 2 < text.size() && static_cast<unsigned char>(text[i + 1]) == 0x80) {
      const auto d = static_cast<unsigned char>(text[i + 2]);
      if (d == 0xA8 || d == 0xA9) cp = 0x2000U + d - 0x80U;  // U+2028 line, U+2029 paragraph separator
    }
    if (cp == 0x110000) continue;
    const bool line_break = cp == '\n' || cp == '\r' || cp == 0x85 || cp == 0x2028 || cp == 0x2029;
    return std::string(line_break ? "a line break (" : "a control character (") + code(cp) + ")" + at(i);
  }
  return {};
}

std::string number_text(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

std::string task_name(std::size_t index) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "task-%04zu", index);
  return buf;
}

fs::path variant_path(const fs::path& dir, std::size_t index) {
  return dir / "variants" / (task_name(index) + ".yaml");
}

fs::path task_dir(const fs::path& dir, std::size_t index) {
  return dir / "tasks" / task_name(index);
}

SweepSpec load_sweep(const fs::path& file) {
  const auto doc = config::ConfigDocument::load_file(file);
  const ConfigNode root = doc.root();
  SweepSpec spec;
  spec.file = file;
  spec.base = fs::weakly_canonical(root.file("base", true));
  if (const auto why = unwritable_reason(spec.base.string()); !why.empty())
    root.fail("base", "the path has " + why + ": it cannot be written into the variant's header comment");
  const auto train = root.optional_child("train");
  if (train) {
    // A training sweep: the base is an aero2-train configuration; each task trains, then evaluates its
    // policy.
    if (root.has("controllers"))
      root.fail("controllers",
                "a training sweep evaluates the policy each task trains; it names no controllers");
    TrainingSpec t;
    const long long steps = train->integer_in("steps", 0, 0, 1LL << 40);
    t.steps = steps > 0 ? std::to_string(steps) : "";
    t.seed = std::to_string(train->integer_in("seed", 1, 0, 1LL << 62));
    if (train->has("evaluate")) t.evaluate = fs::weakly_canonical(train->file("evaluate", true));
    spec.train = t;
    spec.controllers = {kTrainedPolicyName};
  } else {
    spec.controllers = root.strings("controllers", {});
    if (spec.controllers.empty())
      root.fail("controllers", "name at least one controller (lqi, mpc, ppo, ...)");
    const auto known = config::controller_names();
    for (const auto& c : spec.controllers)
      if (std::find(known.begin(), known.end(), c) == known.end())
        root.fail("controllers", "unknown controller '" + c + "'");
  }
  // Reference profiles besides the protocol: built-in names, or files relative to the sweep file (each
  // checked against every variant's pitch bounds in write_plan).
  {
    const auto& builtin = daemon::profile_names();
    for (const auto& p : root.strings("profiles", {})) {
      std::string entry = p;
      if (std::find(builtin.begin(), builtin.end(), p) == builtin.end()) {
        fs::path f(p);
        if (f.is_relative()) f = file.parent_path() / f;
        std::error_code ec;
        if (!fs::is_regular_file(f, ec)) root.fail("profiles", "not a built-in profile nor a file: " + p);
        entry = fs::weakly_canonical(f).string();
        if (const auto why = unwritable_reason(entry); !why.empty())
          root.fail("profiles", "the path " + p + " has " + why);
      }
      for (const auto& q : spec.profiles)
        if (profile_entry_name(q) == profile_entry_name(entry))
          root.fail("profiles", "two profiles named '" + profile_entry_name(entry) + "'");
      spec.profiles.push_back(entry);
    }
  }
  // In a training sweep `seed` and `steps` are aero2-train's arguments: whole numbers, never drawn at random.
  const auto is_train_argument = [&](const std::string& k) {
    return spec.train && (k == kTrainSeedKey || k == kTrainStepsKey);
  };

  if (const auto set = root.optional_child("set")) {
    for (const auto& k : set->keys()) {
      check_key(*set, k);
      spec.key_where.emplace_back(k, where_written(*set, k));
      spec.set.emplace_back(k, set->string(k));
      check_value(*set, k, spec.set.back().second);
    }
  }
  const auto grid = root.optional_child("grid");
  const auto random = root.optional_child("random");
  if (grid && random) root.fail("random", "a sweep is a grid or random samples, not both");
  if (!grid && !random) root.fail_here("missing 'grid' or 'random': the keys to sweep");
  if (grid) {
    if (grid->keys().empty()) grid->fail_here("a grid needs at least one key");
    for (const auto& k : grid->keys()) {
      check_key(*grid, k);
      spec.key_where.emplace_back(k, where_written(*grid, k));
      GridAxis axis{k, grid->strings(k, {})};
      if (axis.values.empty()) grid->fail(k, "expected a non-empty list of values");
      for (const auto& v : axis.values) check_value(*grid, k, v);
      if (is_train_argument(k))
        for (const auto& v : axis.values)
          if (!is_whole(v) || (k == kTrainStepsKey && std::stoull(v) == 0))
            grid->fail(k, "'" + v + "' is not a whole number" +
                              (k == kTrainStepsKey ? " ≥ 1" : std::string()) + " (aero2-train --" + k + ")");
      spec.grid.push_back(axis);
    }
  } else {
    spec.samples = static_cast<std::size_t>(random->integer_in("samples", 0, 1, 100000));
    spec.seed = static_cast<std::uint64_t>(random->integer_in("seed", 1, 0, (1LL << 62)));
    for (const bool log : {false, true}) {
      const char* section = log ? "log_uniform" : "uniform";
      if (const auto axes = random->optional_child(section)) {
        for (const auto& k : axes->keys()) {
          check_key(*axes, k);
          spec.key_where.emplace_back(k, where_written(*axes, k));
          if (is_train_argument(k))
            axes->fail(k, "aero2-train's --" + k + " is a whole number: sweep it in a grid, not at random");
          const auto range = axes->numbers(k, 2);
          if (!(range[0] < range[1])) axes->fail(k, "expected [lo, hi] with lo < hi");
          if (log && !(range[0] > 0.0)) axes->fail(k, "a log-uniform range must be positive");
          spec.random.push_back({k, range[0], range[1], log});
        }
      }
    }
    if (spec.random.empty()) random->fail_here("random samples need keys under 'uniform' or 'log_uniform'");
  }
  if (spec.train && spec.train->steps.empty() &&
      std::none_of(spec.grid.begin(), spec.grid.end(),
                   [](const GridAxis& a) { return a.key == kTrainStepsKey; }))
    train->fail("steps", "missing: the training budget of every task (aero2-train --steps)");
  doc.reject_unknown_keys();
  return spec;
}

TrainArguments train_arguments(const Plan& plan, const Task& task) {
  if (!plan.train) throw std::logic_error("train_arguments: not a training plan");
  TrainArguments a{plan.train->steps, plan.train->seed};
  for (std::size_t k = 0; k < plan.keys.size(); ++k) {
    if (plan.keys[k] == kTrainStepsKey) a.steps = task.values[k];
    if (plan.keys[k] == kTrainSeedKey) a.seed = task.values[k];
  }
  return a;
}

Plan expand(const SweepSpec& spec) {
  Plan plan;
  plan.controllers = spec.controllers;
  plan.profiles = spec.profiles;
  plan.train = spec.train;
  if (!spec.grid.empty()) {
    plan.kind = "grid";
    std::size_t count = 1;
    for (const auto& a : spec.grid) {
      plan.keys.push_back(a.key);
      count *= a.values.size();
      if (count > 100000) throw ConfigError(spec.file.string() + ": grid: more than 100000 variants");
    }
    for (std::size_t i = 0; i < count; ++i) {
      Task t{i, std::vector<std::string>(spec.grid.size())};
      std::size_t rest = i;
      for (std::size_t k = spec.grid.size(); k-- > 0;) {  // the last key varies fastest
        t.values[k] = spec.grid[k].values[rest % spec.grid[k].values.size()];
        rest /= spec.grid[k].values.size();
      }
      plan.tasks.push_back(t);
    }
  } else {
    plan.kind = "random";
    for (const auto& a : spec.random) plan.keys.push_back(a.key);
    SplitMix64 rng{spec.seed};
    for (std::size_t i = 0; i < spec.samples; ++i) {
      Task t{i, {}};
      for (const auto& a : spec.random) {
        const double u = rng.unit();
        const double v = a.log ? std::exp(std::log(a.lo) + u * (std::log(a.hi) - std::log(a.lo)))
                               : a.lo + u * (a.hi - a.lo);
        t.values.push_back(number_text(v));
      }
      plan.tasks.push_back(t);
    }
  }
  return plan;
}

std::string variant_yaml(const SweepSpec& spec, const Plan& plan, const Task& task) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(spec.base.string());
  } catch (const YAML::Exception& e) {
    throw ConfigError(spec.base.string() + ": " + e.what());
  }
  absolutise_paths(root, spec.base.parent_path());
  const std::string where = spec.file.string();
  for (const auto& [k, v] : spec.set) set_key(root, k, v, where + ": set");
  std::string values;
  for (std::size_t k = 0; k < plan.keys.size(); ++k) {
    const bool train_argument =
        plan.train && (plan.keys[k] == kTrainSeedKey || plan.keys[k] == kTrainStepsKey);
    if (!train_argument) set_key(root, plan.keys[k], task.values[k], where + ": " + plan.kind);
    values += (k ? ", " : "") + plan.keys[k] + "=" + task.values[k];
  }
  if (plan.train) {
    const auto a = train_arguments(plan, task);
    values += "\n# aero2-train --steps " + a.steps + " --seed " + a.seed;
  }
  YAML::Emitter out;
  emit(out, root);
  return "# aero2-sweep " + task_name(task.index) + ": " + values + "\n# base: " + spec.base.string() + "\n" +
         out.c_str() + "\n";
}

std::string plan_json(const Plan& plan) {
  nlohmann::json j;
  j["kind"] = plan.kind;
  j["keys"] = plan.keys;
  j["controllers"] = plan.controllers;
  if (!plan.profiles.empty()) j["profiles"] = plan.profiles;
  nlohmann::json tasks = nlohmann::json::array();
  for (const auto& t : plan.tasks) tasks.push_back({{"index", t.index}, {"values", t.values}});
  j["tasks"] = tasks;
  if (plan.train)
    j["train"] = {{"steps", plan.train->steps},
                  {"seed", plan.train->seed},
                  {"evaluate", plan.train->evaluate.string()}};
  return j.dump(1) + "\n";
}

Plan read_plan(const fs::path& dir) {
  const fs::path file = dir / "plan.json";
  std::error_code ec;
  if (!fs::is_regular_file(file, ec))
    throw std::runtime_error(file.string() + ": no sweep here (run `aero2-sweep expand` first)");
  try {
    const auto j = nlohmann::json::parse(read_text(file));
    Plan plan;
    plan.kind = j.at("kind").get<std::string>();
    plan.keys = j.at("keys").get<std::vector<std::string>>();
    plan.controllers = j.at("controllers").get<std::vector<std::string>>();
    if (j.contains("profiles")) plan.profiles = j.at("profiles").get<std::vector<std::string>>();
    for (const auto& t : j.at("tasks")) {
      Task task{t.at("index").get<std::size_t>(), t.at("values").get<std::vector<std::string>>()};
      if (task.index != plan.tasks.size() || task.values.size() != plan.keys.size())
        throw std::runtime_error("task " + std::to_string(plan.tasks.size()) + " is malformed");
      plan.tasks.push_back(task);
    }
    if (j.contains("train")) {
      const auto& t = j.at("train");
      plan.train = TrainingSpec{t.at("steps").get<std::string>(), t.at("seed").get<std::string>(),
                                t.at("evaluate").get<std::string>()};
    }
    return plan;
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(file.string() + ": malformed: " + e.what());
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(file.string() + ": malformed: " + e.what());
  }
}

void write_plan(const SweepSpec& spec, const Plan& plan, const fs::path& dir, const fs::path& train_program) {
  if (plan.train && train_program.empty())
    throw std::logic_error("write_plan: a training sweep needs aero2-train");
  std::error_code ec;
  const std::string json = plan_json(plan);
  const fs::path plan_file = dir / "plan.json";
  const bool existing = fs::is_regular_file(plan_file, ec);
  // --out is this sweep's folder (run again: resumed), a new or empty one, or one whose expansion stopped at
  // a bad variant (only variants/, no plan.json yet). Anything else is a usage error, found before anything
  // is written there (exit 2, not the exit 1 of a failed task).
  if (existing && read_text(plan_file) != json)
    throw ConfigError(dir.string() + ": this folder holds another sweep (its plan.json differs from " +
                      spec.file.string() + "'s); use another --out, or remove the folder to start again");
  if (!existing && fs::is_directory(dir, ec)) {
    for (const auto& e : fs::directory_iterator(dir, ec))
      if (e.path().filename() != "variants")
        throw ConfigError(dir.string() + ": not empty and holds no sweep (no plan.json; it has " +
                          e.path().filename().string() + "); use an empty or new --out");
  }
  fs::create_directories(dir / "variants", ec);
  if (ec) throw std::runtime_error((dir / "variants").string() + ": cannot create: " + ec.message());
  const auto known = config::controller_names();
  for (const auto& task : plan.tasks) {
    const std::string text = variant_yaml(spec, plan, task);
    const fs::path path = variant_path(dir, task.index);
    if (existing && fs::is_regular_file(path, ec)) {
      if (read_text(path) != text)
        throw ConfigError(path.string() +
                          ": differs from the variant the sweep makes now (the base configuration "
                          "changed?); use another --out, or remove the folder to start again");
      continue;
    }
    write_text_atomically(path, text);
    // Every variant is checked before any task runs: a bad value is found now, not hours later.
    if (plan.train) {
      try {
        check_training_variant(train_program, path, train_arguments(plan, task), task_dir(dir, task.index));
      } catch (const ConfigError& e) {
        throw ConfigError(locate_variant_error(spec, plan, task, path, e.what()));
      }
      continue;
    }
    const auto system = [&] {
      try {
        return config::load_system_config(path);
      } catch (const ConfigError& e) {
        throw ConfigError(locate_variant_error(spec, plan, task, path, e.what()));
      }
    }();
    for (const auto& c : plan.controllers)
      if (!config::controller_configured(system, c))
        throw ConfigError(path.string() + ": controller '" + c + "' is not configured in this variant");
    for (const auto& p : plan.profiles) {
      if (profile_entry_name(p) == p) continue;  // a built-in profile
      try {
        (void)config::load_profile_file(p, config::profile_bounds(system));
      } catch (const ConfigError& e) {
        throw ConfigError(std::string(e.what()) + " (profiles: in " + path.string() + ")");
      }
    }
  }
  if (!existing) write_text_atomically(plan_file, json);
}

std::string profile_entry_name(const std::string& entry) {
  if (entry.find('/') == std::string::npos) return entry;
  return fs::path(entry).stem().string();
}

std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot open");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace aero2::sweep
