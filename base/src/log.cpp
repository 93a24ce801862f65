#include "aero2/base/log.hpp"

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <sys/stat.h>

#include <cstdio>
#include <cstdlib>
#include <memory>

#ifdef AERO2_HAVE_SYSTEMD
#include <spdlog/sinks/systemd_sink.h>
#endif

namespace aero2::log {

namespace {

// "%*": "warning: " (the level and a colon) above info, nothing at info and below, so that ordinary progress
// reads "aero2-eval: [ 1/27] ..." and a problem "aero2-eval: error: ...".
class LevelPrefix final : public spdlog::custom_flag_formatter {
 public:
  void format(const spdlog::details::log_msg& msg, const std::tm& /*tm*/,
              spdlog::memory_buf_t& dest) override {
    if (msg.level <= spdlog::level::info) return;
    const auto name = spdlog::level::to_string_view(msg.level);
    dest.append(name.data(), name.data() + name.size());
    dest.push_back(':');
    dest.push_back(' ');
  }
  std::unique_ptr<custom_flag_formatter> clone() const override { return std::make_unique<LevelPrefix>(); }
};

}  // namespace

const std::vector<std::string>& level_names() {
  static const std::vector<std::string> names{"trace", "debug",    "info", "warning",
                                              "error", "critical", "off"};
  return names;
}

std::optional<spdlog::level::level_enum> parse_level(std::string_view name) {
  const auto& names = level_names();
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (names[i] == name) return static_cast<spdlog::level::level_enum>(i);  // spdlog's order, trace = 0
  }
  return std::nullopt;
}

bool stderr_is_journal() {
  const char* stream = std::getenv("JOURNAL_STREAM");
  if (stream == nullptr) return false;
  unsigned long long dev = 0, ino = 0;
  if (std::sscanf(stream, "%llu:%llu", &dev, &ino) != 2) return false;
  struct stat st {};
  if (::fstat(2, &st) != 0) return false;
  return static_cast<unsigned long long>(st.st_dev) == dev &&
         static_cast<unsigned long long>(st.st_ino) == ino;
}

Sink init(std::string_view program, spdlog::level::level_enum level) {
  static_assert(spdlog::level::trace == 0 && spdlog::level::off == 6, "level_names() follows spdlog's order");
  const std::string name(program);
  std::shared_ptr<spdlog::logger> logger;
  Sink where = Sink::stderr_text;
#ifdef AERO2_HAVE_SYSTEMD
  if (stderr_is_journal()) {
    // The journal keeps time, identifier and priority itself: the entry is the message alone.
    logger = std::make_shared<spdlog::logger>(name, std::make_shared<spdlog::sinks::systemd_sink_mt>(name));
    where = Sink::journal;
  }
#endif
  if (!logger) {
    logger = std::make_shared<spdlog::logger>(name, std::make_shared<spdlog::sinks::stderr_sink_mt>());
    auto formatter = std::make_unique<spdlog::pattern_formatter>();
    formatter->add_flag<LevelPrefix>('*').set_pattern("%n: %*%v");
    logger->set_formatter(std::move(formatter));
  }
  logger->set_level(level);
  logger->flush_on(spdlog::level::trace);  // every entry reaches stderr or the journal before a crash or exit
  spdlog::set_default_logger(std::move(logger));
  return where;
}

spdlog::level::level_enum pick_level(std::string_view command_line, std::string_view configured) {
  if (const auto l = parse_level(command_line)) return *l;
  if (const auto l = parse_level(configured)) return *l;
  return spdlog::level::info;
}

void set_level(spdlog::level::level_enum level) {
  spdlog::default_logger_raw()->set_level(level);
}

}  // namespace aero2::log
