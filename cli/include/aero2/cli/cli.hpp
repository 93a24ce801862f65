// The command line of every aero2 program: CLI11 (Debian libcli11-dev) set up the same way everywhere, so
// that --help, --version, error messages and exit codes agree (docs/architecture.md, "Command lines").
//
//   exit 0  --help (usage on stdout) or --version ("NAME VERSION", VERSION from CMake's project())
//   exit 2  a usage error: "NAME: what is wrong" and "Run with --help for more information." on stderr
//
// Header-only; not real-time code (allocates, prints). Each program's --help is quoted in its doc, and
// tests/test_cli_help.cpp fails when the two differ.
#pragma once

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cctype>
#include <cstdio>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "aero2/base/log.hpp"

#ifndef AERO2_VERSION
#error "AERO2_VERSION comes from cli/CMakeLists.txt (link aero2_cli)"
#endif

namespace aero2::cli {

inline constexpr int kUsageError = 2;

inline constexpr const char* version() {
  return AERO2_VERSION;
}

// An App named `name` whose description is `what`, with --version and the project's error format.
inline void configure(CLI::App& app) {
  app.set_version_flag("--version", app.get_name() + " " + version(), "Print the version and exit");
  app.failure_message([](const CLI::App* a, const CLI::Error& e) {
    return a->get_name() + ": " + e.what() + "\nRun with --help for more information.\n";
  });
  app.get_formatter()->column_width(34);
}

// --log-level LEVEL, the same on every program. `level` stays empty when the option is not given, so that
// the configuration's log.level applies (aero2::log::pick_level).
inline CLI::Option* add_log_level(CLI::App& app, std::string& level) {
  std::string names;
  for (const auto& n : log::level_names()) names += (names.empty() ? "" : ", ") + n;
  return app.add_option("--log-level", level, "Log level: " + names + " (default: log.level, else info)")
      ->type_name("LEVEL")
      ->check(CLI::IsMember(log::level_names()).description(""));
}

// The required --config FILE of the programs that run from one configuration file.
inline CLI::Option* add_config_option(CLI::App& app, std::string& path,
                                      const std::string& what = "System configuration (YAML)") {
  return app.add_option("--config", path, what)->type_name("FILE")->required();
}

namespace detail {

// Levenshtein distance: how many single-character edits turn a into b.
inline std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

// " (did you mean 'X'?)" for the candidate nearest to `word`, when it is near enough to be a typo: at most
// a third of the word's length in edits (two for "--conifg", one for "staus").
inline std::string nearest_hint(std::string_view word, const std::vector<std::string>& candidates) {
  const std::string* best = nullptr;
  std::size_t best_distance = 0;
  for (const auto& c : candidates) {
    const std::size_t d = edit_distance(word, c);
    if (best == nullptr || d < best_distance) {
      best = &c;
      best_distance = d;
    }
  }
  if (best == nullptr || best_distance == 0 || best_distance > std::max<std::size_t>(1, word.size() / 3))
    return {};
  return " (did you mean '" + *best + "'?)";
}

inline bool is_number(std::string_view s) {
  if (s.size() > 1 && (s[0] == '-' || s[0] == '+')) s.remove_prefix(1);
  return !s.empty() && (std::isdigit(static_cast<unsigned char>(s[0])) != 0 || s[0] == '.');
}

// The option `name` ("--x" or "-x") of `app` or of an App above it (options fall through to subcommands).
inline const CLI::Option* find_option(const CLI::App* app, const std::string& name) {
  for (; app != nullptr; app = app->get_parent()) {
    if (const auto* opt = app->get_option_no_throw(name)) return opt;
  }
  return nullptr;
}

inline std::vector<const CLI::App*> named_subcommands(const CLI::App* app) {
  return app->get_subcommands([](const CLI::App* s) { return !s->get_name().empty(); });
}

}  // namespace detail

// The first word of the command line that names no option or subcommand, as a message with the nearest valid
// word ("unknown option '--conifg' (did you mean '--config'?)"); nullopt when every word is known. CLI11
// alone reports what it checks first — a missing required option or subcommand — and hides the typo that
// caused it.
inline std::optional<std::string> unknown_word(const CLI::App& app, int argc, char** argv) {
  const CLI::App* current = &app;
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word == "--") break;
    if (word.size() > 1 && word[0] == '-' && !detail::is_number(word)) {
      const std::string name = word.substr(0, word.find('='));
      const CLI::Option* opt = detail::find_option(current, name);
      if (opt == nullptr) {
        std::vector<std::string> names;
        for (const CLI::App* a = current; a != nullptr; a = a->get_parent()) {
          for (const auto* o : a->get_options()) {
            for (const auto& l : o->get_lnames()) names.push_back("--" + l);
          }
        }
        return "unknown option '" + name + "'" + detail::nearest_hint(name, names);
      }
      // An option that takes a value consumes the next word unless it was given as --name=value.
      if (name.size() == word.size() && opt->get_items_expected_min() > 0) ++i;
      continue;
    }
    const auto subcommands = detail::named_subcommands(current);
    if (subcommands.empty()) continue;  // a positional value
    const auto sub = std::find_if(subcommands.begin(), subcommands.end(),
                                  [&](const CLI::App* s) { return s->check_name(word); });
    if (sub != subcommands.end()) {
      current = *sub;
      continue;
    }
    if (current->get_require_subcommand_min() == 0) continue;  // subcommands optional: a positional
    std::vector<std::string> names;
    for (const auto* s : subcommands) names.push_back(s->get_name());
    return "unknown command '" + word + "'" + detail::nearest_hint(word, names);
  }
  return std::nullopt;
}

// Parses the command line. nullopt: go on; otherwise the program returns the code (0 after --help or
// --version, kUsageError after a usage error, with the message already printed). A usage error names the
// first unknown word, with the nearest valid one, before what CLI11 says.
inline std::optional<int> parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() != 0) {
      if (const auto typo = unknown_word(app, argc, argv)) {
        std::fprintf(stderr, "%s: %s\nRun with --help for more information.\n", app.get_name().c_str(),
                     typo->c_str());
        return kUsageError;
      }
    }
    const int code = app.exit(e);
    return code == 0 ? 0 : kUsageError;
  }
}

}  // namespace aero2::cli
