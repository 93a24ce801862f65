// aero2ctl: the command-line client of aero2d's control socket, and a telemetry receiver (docs/daemon.md).
// Its --help is quoted in docs/daemon.md (tests/test_cli_help.cpp compares them).
//
// Output: readable "key: value" lines (reply_text.hpp), or with --json the daemon's reply as it came.
// Exit codes: 0 ok, 1 an error reply (or a failed check), 2 usage, 3 no daemon or no reply.
#include <arpa/inet.h>
#include <netdb.h>
#include <poll.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "aero2/base/display_number.hpp"
#include "aero2/base/json_depth.hpp"
#include "aero2/base/log.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/daemon/control_socket_server.hpp"
#include "aero2/daemon/reply_text.hpp"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitErrorReply = 1;
constexpr int kExitUsage = 2;
constexpr int kExitNoDaemon = 3;
constexpr std::size_t kMaxReplyBytes = 1 << 20;

// --wait: how long a command waits for a daemon that is starting (its socket not there yet, or not
// listening).
double g_wait_s = 2.0;

class Connection {
 public:
  // A daemon that was just started (`aero2d … &` on the line before) binds its socket within a second: while
  // the socket does not exist yet or nobody listens on it, retry every 50 ms for up to wait_s. Any other
  // error (permissions, a path too long) fails at once.
  explicit Connection(const std::string& path, double wait_s = g_wait_s) {
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path.size() >= sizeof addr.sun_path) throw std::runtime_error("socket path too long: " + path);
    std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(wait_s);
    for (;;) {
      fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
      if (fd_ >= 0 && ::connect(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0) return;
      const int err = errno;
      if (fd_ >= 0) ::close(fd_);
      fd_ = -1;
      const bool starting = err == ENOENT || err == ECONNREFUSED;
      if (!starting || std::chrono::steady_clock::now() >= deadline) {
        throw std::runtime_error("cannot connect to " + path + ": " + std::strerror(err) +
                                 (starting && wait_s > 0 ? fmt::format(" (waited {:g} s)", wait_s) : "") +
                                 " (is aero2d running?)");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  ~Connection() {
    if (fd_ >= 0) ::close(fd_);
  }
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  nlohmann::json request(const std::string& line, int timeout_ms = 5000) {
    std::string out = line + "\n";
    std::size_t sent = 0;
    while (sent < out.size()) {
      const ssize_t n = ::send(fd_, out.data() + sent, out.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) {
        // The daemon may have answered and closed before reading (e.g. "too many clients"): its reply is
        // still in our receive buffer. Print that rather than the broken pipe.
        const int err = errno;
        if (read_pending_reply()) break;
        throw std::runtime_error(std::string("send: ") + std::strerror(err));
      }
      sent += static_cast<std::size_t>(n);
    }
    for (;;) {
      const auto nl = buffer_.find('\n');
      if (nl != std::string::npos) {
        const std::string reply = buffer_.substr(0, nl);
        buffer_.erase(0, nl + 1);
        auto j = nlohmann::json::parse(reply, nullptr, false);
        if (j.is_discarded() || aero2::base::json_nesting_depth(reply) > 32) {
          throw std::runtime_error("malformed reply from the daemon");
        }
        return j;
      }
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, timeout_ms) <= 0) throw std::runtime_error("no reply from the daemon");
      char buf[65536];
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) throw std::runtime_error("the daemon closed the connection");
      buffer_.append(buf, static_cast<std::size_t>(n));
      if (buffer_.size() > kMaxReplyBytes) throw std::runtime_error("reply too large");
    }
  }

 private:
  // Whatever the daemon already sent, without waiting; true when it holds a whole reply line.
  bool read_pending_reply() {
    char buf[65536];
    for (;;) {
      const ssize_t n = ::recv(fd_, buf, sizeof buf, MSG_DONTWAIT);
      if (n <= 0) break;
      buffer_.append(buf, static_cast<std::size_t>(n));
      if (buffer_.size() > kMaxReplyBytes) break;
    }
    return buffer_.find('\n') != std::string::npos;
  }

  int fd_ = -1;
  std::string buffer_;
};

bool g_json = false;  // --json: print replies as they came

// A reply, readable (errors on stderr) or raw. Returns the exit code it stands for.
int print_reply(const nlohmann::json& reply, bool is_status = false) {
  const bool ok = reply.is_object() && reply.value("ok", false);
  if (g_json) {
    std::printf("%s\n", reply.dump(2).c_str());
  } else if (!ok) {
    std::string text = aero2::daemon::reply_text(reply);
    if (!text.empty() && text.back() == '\n') text.pop_back();
    if (text.rfind("error: ", 0) == 0) text.erase(0, 7);  // the logger writes "aero2ctl: error: "
    spdlog::error("{}", text);
  } else {
    const std::string text = is_status ? aero2::daemon::status_text(reply) : aero2::daemon::reply_text(reply);
    std::fputs(text.c_str(), stdout);
  }
  return ok ? kExitOk : kExitErrorReply;
}

double num(const nlohmann::json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : std::nan("");
}

// aero2ctl commission: begin, every step with its prompt and result, finish (the report). Exit 0 when every
// check passed, 1 when one failed or the daemon refused.
int commission(const std::string& socket, bool assume_yes) {
  Connection c(socket);
  constexpr int kStepTimeoutMs = 120000;  // the hand step waits up to commissioning.hand_timeout_s
  auto begin = c.request(R"({"cmd":"commission","step":"begin"})", kStepTimeoutMs);
  if (!begin.value("ok", false)) return print_reply(begin);
  const auto& limits = begin["limits"];
  std::printf("Commissioning: the control loop is stopped; pulses limited to ±%.1f V and ±%.1f deg.\n",
              limits.value("pulse_voltage", 0.0), limits.value("pitch_limit_deg", 0.0));
  const bool interactive = !assume_yes && ::isatty(STDIN_FILENO) != 0;
  bool all = true;
  for (const auto& step : begin["steps"]) {
    const std::string name = step.value("name", "");
    std::printf("\n[%s] %s\n", name.c_str(), step.value("prompt", "").c_str());
    if (interactive && name != "rate") {
      std::printf("Press Enter to start (the step times out by itself)... ");
      std::fflush(stdout);
      int ch = 0;
      while ((ch = std::getchar()) != '\n' && ch != EOF) {
      }
    }
    std::fflush(stdout);
    const nlohmann::json req = {{"cmd", "commission"}, {"step", name}};
    const auto r = c.request(req.dump(), kStepTimeoutMs);
    if (!r.value("ok", false)) {
      print_reply(r);
      all = false;
      break;
    }
    for (const auto& check : r["checks"]) {
      const bool pass = check.value("pass", false);
      all = all && pass;
      std::printf("  %s %-18s %s\n", pass ? "PASS" : "FAIL", check.value("name", "").c_str(),
                  check.value("detail", "").c_str());
    }
  }
  const auto fin = c.request(R"({"cmd":"commission","step":"finish"})", kStepTimeoutMs);
  if (!fin.value("ok", false)) return print_reply(fin);
  std::printf("\nReport: %s (%s); largest voltage %.2f V, largest pitch %.2f deg. The loop is disarmed.\n",
              fin.value("report", "").c_str(),
              fin.value("passed", false) ? "every check passed" : "NOT passed",
              fin.value("max_abs_voltage", 0.0), fin.value("max_abs_pitch_deg", 0.0));
  return all && fin.value("passed", false) ? kExitOk : kExitErrorReply;
}

// aero2ctl identify [--plan NAME] [--wait]: starts the experiment; with --wait, shows its progress once a
// second and its outcome at the end (exit 0 when it completed, 1 when it was stopped, faulted or refused).
int identify(const std::string& socket, const std::string& plan, bool wait) {
  Connection c(socket);
  nlohmann::json req = {{"cmd", "identify"}};
  if (!plan.empty()) req["plan"] = plan;
  const auto reply = c.request(req.dump());
  const int code = print_reply(reply);
  if (code != kExitOk || !wait) return code;
  const double duration = num(reply, "duration_s");
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::duration<double>((std::isfinite(duration) ? duration : 600.0) + 60.0);
  while (std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::seconds(1));
    const auto s = c.request(R"({"cmd":"status"})");
    const auto it = s.find("identify");
    if (it == s.end() || !it->is_object()) break;
    const auto& id = *it;
    if (id.value("active", false)) {
      if (!g_json) {
        std::printf("identify: %s, %.0f s of %.0f s\n", id.value("phase", "?").c_str(), num(id, "elapsed_s"),
                    num(id, "duration_s"));
        std::fflush(stdout);
      }
      continue;
    }
    const auto last = id.value("last", nlohmann::json::object());
    if (g_json) {
      std::printf("%s\n", last.dump(2).c_str());
    } else {
      std::printf("identify: %s; recording %s, sidecar %s\n", last.value("ended", "?").c_str(),
                  last.value("recording", "?").c_str(), last.value("sidecar", "?").c_str());
      for (const char* key : {"fault", "error", "recording_error"}) {
        const std::string text = last.value(key, "");
        if (!text.empty()) std::printf("  %s: %s\n", key, text.c_str());
      }
    }
    return last.value("ended", "") == "completed" && !last.contains("error") ? kExitOk : kExitErrorReply;
  }
  spdlog::error("identify: no outcome from the daemon");
  return kExitErrorReply;
}

int watch(const std::string& socket, int interval_ms, long count) {
  Connection c(socket);
  const bool tty = ::isatty(STDOUT_FILENO) != 0;
  for (long i = 0; count <= 0 || i < count; ++i) {
    const auto s = c.request(R"({"cmd":"status"})");
    if (!s.value("ok", false)) return print_reply(s);
    const auto& loop = s.at("loop");
    const auto& wake = loop.at("wakeup_latency_us");
    const std::string controller = s.value("controller", "?");
    const std::string state = s.value("state", "?");
    if (tty) {
      std::printf("\033[H\033[2J");
      std::printf("aero2d  %s  controller %s  backend %s%s\n\n", state.c_str(), controller.c_str(),
                  s.value("backend", "?").c_str(),
                  s.at("rt").value("degraded", false) ? "  [RT DEGRADED]" : "");
      std::printf("  pitch      %8.3f deg\n  reference  %8.3f deg\n  voltage    %8.3f V\n\n",
                  num(s, "pitch_deg"), num(s, "reference_deg"), num(s, "voltage"));
      std::printf("  loop       period %.0f us, ticks %.0f, overruns %.0f\n", num(loop, "period_us"),
                  num(loop, "ticks"), num(loop, "overruns"));
      std::printf("  wake-up    p50 %.0f  p99 %.0f  max %.0f us\n", num(wake, "p50"), num(wake, "p99"),
                  num(wake, "max"));
      if (s.contains("profile") && s["profile"].is_object()) {
        std::printf("  profile    %s  %.1f / %.0f s\n", s["profile"].value("name", "?").c_str(),
                    num(s["profile"], "elapsed_s"), num(s["profile"], "duration_s"));
      }
      std::printf("\n(Ctrl-C to quit)\n");
    } else {
      std::printf(
          "t=%.3f state=%s controller=%s pitch_deg=%.3f reference_deg=%.3f voltage=%.3f p99_us=%.0f "
          "max_us=%.0f overruns=%.0f\n",
          num(s, "time_s"), state.c_str(), controller.c_str(), num(s, "pitch_deg"), num(s, "reference_deg"),
          num(s, "voltage"), num(wake, "p99"), num(wake, "max"), num(loop, "overruns"));
    }
    std::fflush(stdout);
    std::this_thread::sleep_for(std::chrono::milliseconds(interval_ms));
  }
  return kExitOk;
}

// One telemetry datagram as a line of the terminal reader (`listen --print N`), under print_header()'s names.
void print_datagram(const nlohmann::json& j) {
  const auto& a = j["aero2"];
  const auto number = [&](const char* key) {
    const auto it = a.find(key);
    return it != a.end() && it->is_number() ? it->get<double>() : std::nan("");
  };
  std::printf("%9.3f %9lld %-9s %-10s %8.2f %8.2f %7.2f %s\n", j["timestamp"].get<double>(),
              a.value("seq", -1LL), a.value("state", "?").c_str(), a.value("controller", "?").c_str(),
              aero2::display_number(number("reference_deg"), 2),
              aero2::display_number(number("pitch_deg"), 2), aero2::display_number(number("voltage"), 2),
              a.value("fault", "none").c_str());
  std::fflush(stdout);
}

void print_header() {
  std::printf("%9s %9s %-9s %-10s %8s %8s %7s %s\n", "t_s", "seq", "state", "controller", "ref_deg",
              "pitch_deg", "volts", "fault");
}

// Receives telemetry datagrams, parses each one and checks the sequence: the acceptance check for
// "telemetry at every tick arrives with no seq gaps". print_every > 0: also a line per print_every-th
// datagram (and the closing one) in the terminal, the summary after them.
int listen(const std::string& where, double duration_s, std::uint64_t print_every) {
  std::string host = "127.0.0.1";
  std::string port = where;
  const auto colon = where.rfind(':');
  if (colon != std::string::npos) {
    host = where.substr(0, colon);
    port = where.substr(colon + 1);
    if (host.size() >= 2 && host.front() == '[') host = host.substr(1, host.size() - 2);
  }
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* found = nullptr;
  if (getaddrinfo(host.c_str(), port.c_str(), &hints, &found) != 0) {
    spdlog::error("cannot resolve {}", where);
    return kExitUsage;
  }
  const int fd = ::socket(found->ai_family, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  const int rcvbuf = 8 << 20;
  setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
  if (fd < 0 || ::bind(fd, found->ai_addr, found->ai_addrlen) != 0) {
    spdlog::error("cannot bind {}: {}", where, std::strerror(errno));
    freeaddrinfo(found);
    return kExitUsage;
  }
  freeaddrinfo(found);
  std::uint64_t received = 0, parse_errors = 0, missing = 0, gaps = 0, reordered = 0;
  long long first_seq = -1, last_seq = -1;
  bool closing_seen = false;
  nlohmann::json last;
  const auto start = std::chrono::steady_clock::now();
  char buf[65536];
  while (!closing_seen) {
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (duration_s > 0.0 && elapsed >= duration_s) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 200) <= 0) continue;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) continue;
    ++received;
    auto j = nlohmann::json::parse(std::string_view(buf, static_cast<std::size_t>(n)), nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("aero2") || !j["aero2"].is_object() ||
        !j.contains("timestamp") || !j["timestamp"].is_number()) {
      ++parse_errors;
      continue;
    }
    const auto& a = j["aero2"];
    const long long seq = a.value("seq", -1LL);
    if (first_seq < 0) first_seq = seq;
    if (last_seq >= 0) {
      if (seq > last_seq + 1) {
        ++gaps;
        missing += static_cast<std::uint64_t>(seq - last_seq - 1);
      } else if (seq <= last_seq) {
        ++reordered;
      }
    }
    if (seq > last_seq) last_seq = seq;
    // The daemon's closing datagram: final, amplifiers off.
    if (a.value("final", 0) == 1 && a.value("amplifiers", 1) == 0) closing_seen = true;
    if (print_every > 0 && !g_json) {
      if (received == 1) print_header();
      if ((received - 1) % print_every == 0 || closing_seen) print_datagram(j);
    }
    last = std::move(j);
  }
  ::close(fd);
  nlohmann::json summary{{"received", received},
                         {"parse_errors", parse_errors},
                         {"first_seq", first_seq},
                         {"last_seq", last_seq},
                         {"gaps", gaps},
                         {"missing", missing},
                         {"reordered", reordered},
                         {"closing_seen", closing_seen},
                         {"last", last}};
  if (g_json) {
    std::printf("%s\n", summary.dump().c_str());
  } else {
    std::fputs(aero2::daemon::listen_text(summary).c_str(), stdout);
  }
  return parse_errors == 0 && missing == 0 ? kExitOk : kExitErrorReply;
}

// A negative number is a value, not an option: "set-reference -5" means −5°. CLI11 2.1 would read "-5" as a
// short option, so it moves to the end, after "--" (everything after "--" is positional).
std::vector<std::string> with_negative_values(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (std::find(args.begin(), args.end(), "--") != args.end()) return args;
  std::vector<std::string> values;
  for (auto it = args.begin(); it != args.end();) {
    const auto& a = *it;
    const bool negative_number =
        a.size() > 1 && a[0] == '-' && (std::isdigit(static_cast<unsigned char>(a[1])) != 0 || a[1] == '.');
    if (negative_number) {
      values.push_back(a);
      it = args.erase(it);
    } else {
      ++it;
    }
  }
  if (!values.empty()) {
    args.emplace_back("--");
    args.insert(args.end(), values.begin(), values.end());
  }
  return args;
}

}  // namespace

int main(int argc, char** argv) {
  aero2::log::init("aero2ctl");  // problems on stderr; the replies are the product and go to stdout
  const char* socket_env = std::getenv("AERO2_SOCKET");
  std::string socket = socket_env != nullptr ? socket_env : "/run/aero2/aero2d.sock";

  CLI::App app{
      "The command-line client of aero2d's control socket (docs/protocol.md), and a telemetry receiver.",
      "aero2ctl"};
  aero2::cli::configure(app);
  app.add_option("--socket", socket,
                 "aero2d's control socket (default /run/aero2/aero2d.sock, or $AERO2_SOCKET)")
      ->type_name("PATH");
  app.add_flag("--json", g_json, "Print the daemon's reply as JSON instead of key: value lines");
  app.add_option("--wait", g_wait_s,
                 "Seconds to wait for a daemon that is starting (its socket missing or not listening yet)")
      ->type_name("S")
      ->check(CLI::Range(0.0, 3600.0).description(""))
      ->capture_default_str();
  app.require_subcommand(1, 1);
  app.fallthrough();  // --socket and --json may also follow the command
  app.footer("Exit codes: 0 ok, 1 error reply or failed check, 2 usage, 3 no daemon or no reply.");

  nlohmann::json req;
  std::string raw;
  auto simple = [&](const char* name, const char* cmd, const char* what) {
    app.add_subcommand(name, what)->callback([&req, cmd] { req = {{"cmd", cmd}}; });
  };
  app.add_subcommand("status", "Print the daemon's status")->callback([&] { req = {{"cmd", "status"}}; });
  double deg = 0.0;
  app.add_subcommand("set-reference", "Hold the pitch reference at DEG degrees")
      ->callback([&] {
        req = {{"cmd", "set_reference"}, {"deg", deg}};
      })
      ->add_option("DEG", deg, "Degrees (within control_socket.max_reference_deg)")
      ->required();
  std::string name;
  app.add_subcommand("run-profile", "Play a reference profile: built-in or of daemon.profile_dir")
      ->callback([&] {
        req = {{"cmd", "run_profile"}, {"name", name}};
      })
      ->add_option(
          "NAME", name,
          "Profile name: paper_80s, paper_steps, step_5 ... step_-40, or a file of daemon.profile_dir "
          "without its extension (a name, never a path)")
      ->required();
  bool force = false;
  auto* select = app.add_subcommand("select", "Switch controller at the next tick");
  select->add_option("NAME", name, "Controller name (see the status)")->required();
  select->add_flag("--force", force, "Switch even when it is not bumpless (needed on a physical backend)");
  select->callback([&] {
    req = {{"cmd", "select"}, {"controller", name}};
    if (force) req["force"] = true;
  });
  bool force_arm = false;
  auto* arm = app.add_subcommand("arm", "Run the controller (a physical backend: enables the amplifiers)");
  arm->add_flag("--force", force_arm,
                "Arm a physical backend without a passed commissioning report for this configuration "
                "(logged, shown in the status)");
  arm->callback([&] {
    req = {{"cmd", "arm"}};
    if (force_arm) req["force"] = true;
  });
  simple("disarm", "disarm", "Hold 0 V");
  simple("reset", "reset", "Clear a latched fault (physical backends); then `arm`");
  bool yes = false;
  auto* commission_cmd =
      app.add_subcommand("commission", "Walk through the bench checks (aero2 backend; docs/bench.md)");
  commission_cmd->add_flag("--yes", yes, "No prompts to confirm (the hand step still waits)");
  simple("stop", "stop", "Stop the daemon (0 V, amplifiers off)");
  std::string file, format;
  auto* record = app.add_subcommand("record", "Record every tick to FILE in the daemon's record.directory");
  record->add_option("FILE", file, "A plain file name (letters, digits, . _ -)")->required();
  record->add_option("FORMAT", format, "csv (default) or binary")->check(CLI::IsMember({"csv", "binary"}));
  record->callback([&] {
    req = {{"cmd", "record"}, {"file", file}};
    if (!format.empty()) req["format"] = format;
  });
  simple("record-stop", "record_stop", "Close the recording");
  std::string plan;
  bool wait_identify = false;
  auto* identify_cmd = app.add_subcommand(
      "identify", "Run the identification experiment: a recording and its sidecar (docs/daemon.md)");
  identify_cmd->add_option("--plan", plan, "A plan of identification.plans (default: identification.plan)")
      ->type_name("NAME");
  identify_cmd->add_flag("--wait", wait_identify, "Show its progress and wait for its outcome");
  app.add_subcommand("send", "Send one raw request line")->add_option("JSON", raw, "The request")->required();
  int interval_ms = 200;
  long count = 0;
  auto* watch_cmd =
      app.add_subcommand("watch", "Live values in the terminal (one line per update when piped)");
  watch_cmd->add_option("--interval", interval_ms, "Milliseconds between updates")
      ->type_name("MS")
      ->check(CLI::Range(10, 3600000).description(""))
      ->capture_default_str();
  watch_cmd->add_option("--count", count, "Stop after N updates (0: never)")
      ->type_name("N")
      ->capture_default_str();
  std::string where;
  double duration = 0.0;
  auto* listen_cmd = app.add_subcommand("listen", "Receive telemetry, check seq gaps, print a summary");
  listen_cmd->add_option("WHERE", where, "[HOST:]PORT to bind")->required();
  listen_cmd->add_option("--duration", duration, "Stop after S seconds (0: at the closing datagram)")
      ->type_name("S")
      ->check(CLI::NonNegativeNumber.description(""));
  std::uint64_t print_every = 0;
  listen_cmd
      ->add_option("--print", print_every,
                   "Also print every N-th datagram as a line: time, state, controller, r, pitch, volts")
      ->type_name("N")
      ->check(CLI::Range(std::uint64_t{1}, std::uint64_t{1} << 32).description(""));

  std::vector<std::string> args = with_negative_values(argc, argv);
  std::vector<char*> argv2{argv[0]};
  for (auto& a : args) argv2.push_back(a.data());
  if (const auto code = aero2::cli::parse(app, static_cast<int>(argv2.size()), argv2.data())) return *code;

  try {
    if (listen_cmd->parsed()) return listen(where, duration, print_every);
    if (commission_cmd->parsed()) return commission(socket, yes);
    if (watch_cmd->parsed()) return watch(socket, interval_ms, count);
    if (identify_cmd->parsed()) return identify(socket, plan, wait_identify);
    Connection c(socket);
    const bool is_status = !req.is_null() && req.value("cmd", "") == "status";
    return print_reply(c.request(raw.empty() ? req.dump() : raw), is_status);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return kExitNoDaemon;
  }
}
