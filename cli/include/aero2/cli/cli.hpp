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
#include <optional>
#include <string>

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

// Parses the command line. nullopt: go on; otherwise the program returns the code (0 after --help or
// --version, kUsageError after a usage error, with the message already printed).
inline std::optional<int> parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kUsageError;
  }
}

}  // namespace aero2::cli
