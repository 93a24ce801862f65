// The one logger of every aero2 program (spdlog's default logger), set up at the start of main().
//
//   under systemd (stderr is the journal stream named by $JOURNAL_STREAM): entries go to the journal through
//     sd_journal_send with PRIORITY= and SYSLOG_IDENTIFIER=<program>, so `journalctl -u aero2d -p warning`
//     selects by level;
//   otherwise: one line per entry on stderr, "<program>: <message>" for info and below,
//     "<program>: warning: <message>" (error, critical likewise) above.
//
// Log with spdlog::info/warn/error(...) after init(). Not real-time safe (formats, allocates, writes): the
// RT thread never logs; its events travel through the lock-free queues (base/spsc_queue.hpp) and are logged
// by the non-RT thread that drains them. Program output that is the product (tables, --help, replies) stays
// on stdout and does not go through the log.
#pragma once

#include <spdlog/spdlog.h>

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace aero2::log {

// The level names of --log-level and log.level, lowest first: trace, debug, info, warning, error, critical,
// off.
const std::vector<std::string>& level_names();
// nullopt for a name not in level_names().
std::optional<spdlog::level::level_enum> parse_level(std::string_view name);

enum class Sink { stderr_text, journal };

// Installs the default logger named `program` at `level`; callable again (e.g. once the configuration's
// log.level is known). Returns where entries go.
Sink init(std::string_view program, spdlog::level::level_enum level = spdlog::level::info);
// Changes the level of the installed logger.
void set_level(spdlog::level::level_enum level);
// The level a program runs at: the command line's (--log-level) when given, else the configuration's
// (log.level), else info. Both names are checked before (CLI11, ConfigNode::choice); an unknown one is info.
spdlog::level::level_enum pick_level(std::string_view command_line, std::string_view configured);

// True when stderr is the journal stream systemd gave this process ($JOURNAL_STREAM is "DEVICE:INODE" of
// stderr), the way sd-daemon(3) says to detect it; $INVOCATION_ID alone (any unit, also a test runner's)
// is not enough, since stderr may be redirected.
bool stderr_is_journal();

}  // namespace aero2::log
