// Every registered controller's plug-in (controllers/include/aero2/controllers/plugin.hpp) against its docs
// and its parser, so that a controller added to the tree is checked without an edit here:
//   - its docs table (ControllerPlugin::doc_file, the first table after doc_heading) lists exactly the
//   schema's
//     keys, in order, with the schema's defaults;
//   - the parser accepts a section holding every schema key (each at its default, or at its example value
//     where the default is derived or the key is required) and refuses a key outside the schema with
//     file:line:key;
//   - writing the defaults explicitly gives the same controller as leaving them out: the two, driven with the
//     same inputs, command the same voltages (bit for bit).
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/external_controller.hpp"
#include "aero2/controllers/plugin.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// As the docs and the schema both write a default: without backticks, with ASCII minus signs, one space.
std::string normalised(std::string text) {
  std::string out;
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text.compare(i, 3, "\u2212") == 0) {  // − (U+2212)
      out += '-';
      i += 2;
    } else if (text[i] != '`') {
      out += text[i];
    }
  }
  std::string collapsed;
  for (const char c : out) {
    if (c == ' ' && (collapsed.empty() || collapsed.back() == ' ')) continue;
    collapsed += c;
  }
  while (!collapsed.empty() && collapsed.back() == ' ') collapsed.pop_back();
  return collapsed;
}

std::vector<std::string> cells(const std::string& row) {
  std::vector<std::string> out;
  std::string cell;
  for (std::size_t i = 1; i < row.size(); ++i) {
    if (row[i] == '|' && row[i - 1] != '\\') {
      out.push_back(normalised(cell));
      cell.clear();
    } else {
      cell += row[i];
    }
  }
  return out;
}

struct DocRow {
  std::string key;
  std::string default_value;
};

// The first table after the line that starts with `heading`; empty when there is none.
std::vector<DocRow> doc_table(const std::string& text, const std::string& heading) {
  std::istringstream in(text);
  std::string line;
  bool found = false;
  while (std::getline(in, line)) {
    if (line.rfind(heading, 0) == 0) {
      found = true;
      break;
    }
  }
  if (!found) return {};
  std::vector<std::string> header;
  std::vector<DocRow> rows;
  std::size_t key_col = 0, default_col = 0;
  while (std::getline(in, line)) {
    if (line.rfind('|', 0) != 0) {
      if (!header.empty()) break;  // the table ended
      continue;
    }
    auto row = cells(line);
    if (header.empty()) {
      header = row;
      key_col = static_cast<std::size_t>(std::find(header.begin(), header.end(), "key") - header.begin());
      default_col =
          static_cast<std::size_t>(std::find(header.begin(), header.end(), "default") - header.begin());
      continue;
    }
    if (!row.empty() && row[0].find("---") == 0) continue;
    if (key_col < row.size() && default_col < row.size()) rows.push_back({row[key_col], row[default_col]});
  }
  return rows;
}

// The YAML value a schema key is written with: its example, else its default.
std::string value_of(const ctl::SchemaKey& k) {
  return k.example.empty() ? normalised(k.default_value) : k.example;
}

// A section (as YAML under `path`) holding the given dotted keys with their values.
std::string section_yaml(const std::string& path,
                         const std::vector<std::pair<std::string, std::string>>& keys) {
  std::map<std::string, std::vector<std::pair<std::string, std::string>>> nested;  // first segment → rest
  std::vector<std::pair<std::string, std::string>> flat;
  for (const auto& [key, value] : keys) {
    const auto dot = key.find('.');
    if (dot == std::string::npos) {
      flat.emplace_back(key, value);
    } else {
      nested[key.substr(0, dot)].emplace_back(key.substr(dot + 1), value);
    }
  }
  std::string yaml;
  std::string indent;
  std::size_t from = 0;
  for (std::size_t dot = path.find('.'); dot != std::string::npos; dot = path.find('.', from)) {
    yaml += indent + path.substr(from, dot - from) + ":\n";
    indent += "  ";
    from = dot + 1;
  }
  yaml += indent + path.substr(from) + ":" + (keys.empty() ? " {}\n" : "\n");
  indent += "  ";
  for (const auto& [key, value] : flat) yaml += indent + key + ": " + value + "\n";
  for (const auto& [group, inner] : nested) {
    yaml += indent + group + ":\n";
    for (const auto& [key, value] : inner) yaml += indent + "  " + key + ": " + value + "\n";
  }
  return yaml;
}

// Keys the section test can write: not those of a named sub-section (identification.plans.NAME.*).
bool writable(const ctl::SchemaKey& k) {
  return k.key.find("NAME") == std::string::npos && (!k.derived || !k.example.empty());
}

// Drives a controller with a fixed input sequence (a reference step and a swinging pitch) and returns the
// voltages it commands.
std::vector<double> drive(ctl::Controller& c) {
  c.prepare(ctl::ExecutionMode::virtual_clock);
  std::vector<double> out;
  ctl::ControlInput in;
  c.reset(in);
  double applied = 0.0;
  for (int k = 0; k < 150; ++k) {
    in.time_s = k * c.period_s();
    in.reference_rad = k < 20 ? 0.0 : 0.2;
    in.pitch_rad = 0.1 * std::sin(0.7 * in.time_s);
    in.applied_voltage = applied;
    const auto o = c.update(in);
    applied = std::clamp(o.voltage, -24.0, 24.0);
    out.push_back(o.voltage);
  }
  return out;
}

const std::string kPretend = AERO2_SOURCE_DIR "/configs/plugin-test.yaml";

}  // namespace

TEST_CASE("every registered controller's docs table lists its schema's keys and defaults", "[plugins]") {
  for (const auto& p : config::registered_controllers()) {
    if (!p.parse) continue;  // a run-time entry without a section
    INFO("controller '" << p.name << "', " << p.doc_file << " after '" << p.doc_heading << "'");
    REQUIRE_FALSE(p.doc_file.empty());
    REQUIRE_FALSE(p.schema.empty());
    const auto rows = doc_table(read_text(AERO2_SOURCE_DIR "/" + p.doc_file), p.doc_heading);
    REQUIRE(rows.size() == p.schema.size());
    for (std::size_t i = 0; i < rows.size(); ++i) {
      INFO("row " << i + 1);
      CHECK(rows[i].key == p.schema[i].key);
      CHECK(rows[i].default_value == normalised(p.schema[i].default_value));
    }
  }
}

TEST_CASE("every registered controller's parser accepts its schema's keys and refuses others", "[plugins]") {
  for (const auto& p : config::registered_controllers()) {
    if (!p.parse) continue;
    INFO("controller '" << p.name << "'");
    std::vector<std::pair<std::string, std::string>> every, needed;
    for (const auto& k : p.schema) {
      if (!writable(k)) continue;
      every.emplace_back(k.key, value_of(k));
      if (k.derived) needed.emplace_back(k.key, k.example);
    }
    const std::string path = p.section_path();
    const std::string all_keys = section_yaml(path, every);
    INFO(all_keys);
    const auto with_all = config::load_system_config_string(all_keys, kPretend);
    REQUIRE(config::controller_configured(with_all, p.name));

    auto bogus = every;
    bogus.emplace_back("not_a_key_of_it", "1");
    CHECK_THROWS_WITH(config::load_system_config_string(section_yaml(path, bogus), kPretend),
                      Catch::Contains(path + ".not_a_key_of_it: unknown key"));

    // The defaults written out make the same controller as the defaults left out.
    const auto with_needed = config::load_system_config_string(section_yaml(path, needed), kPretend);
    if (p.one_instance) {
      // external: building it listens on the socket and waits for a process; its parsed settings are
      // compared instead.
      const auto& a = with_all.section<ctl::ExternalParams>(p.name);
      const auto& b = with_needed.section<ctl::ExternalParams>(p.name);
      CHECK(a.period_s == b.period_s);
      CHECK(a.deadline_fraction == b.deadline_fraction);
      CHECK(a.on_miss == b.on_miss);
      CHECK(a.connect_timeout_s == b.connect_timeout_s);
      CHECK(a.command == b.command);
      continue;
    }
    auto a = config::make_controller(with_all, p.name);
    auto b = config::make_controller(with_needed, p.name);
    CHECK(drive(*a) == drive(*b));
  }
}
