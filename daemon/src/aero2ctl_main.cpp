// aero2ctl: the command-line client of aero2d's control socket, and a telemetry receiver (docs/daemon.md).
//
//   aero2ctl [--socket PATH] status | set-reference DEG | select NAME [--force] | run-profile NAME | arm |
//            disarm | reset | commission [--yes] | stop | record FILE [csv|binary] | record-stop | send JSON
//            | watch [--interval MS] [--count N]
//   aero2ctl listen [HOST:]PORT [--duration S]
#include <arpa/inet.h>
#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "aero2/base/json_depth.hpp"
#include "aero2/base/log.hpp"
#include "aero2/daemon/control_socket_server.hpp"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitErrorReply = 1;
constexpr int kExitUsage = 2;
constexpr int kExitNoDaemon = 3;
constexpr std::size_t kMaxReplyBytes = 1 << 20;

void usage(std::FILE* out) {
  std::fprintf(out,
               "usage: aero2ctl [--socket PATH] COMMAND\n"
               "  status                 print the daemon's status (JSON)\n"
               "  set-reference DEG      hold the pitch reference at DEG degrees\n"
               "  run-profile NAME       play a reference profile (paper_80s, paper_steps, step_10, ...)\n"
               "  select NAME [--force]  switch controller (a switch that is not bumpless needs --force\n"
               "                         on a physical backend)\n"
               "  arm | disarm           run the controller / hold 0 V\n"
               "  reset                  clear a latched fault (physical backends); then `arm`\n"
               "  commission [--yes]     walk through the bench checks (aero2 backend; docs/bench.md);\n"
               "                         --yes: no prompts to confirm (the hand step still waits)\n"
               "  stop                   stop the daemon (0 V, amplifiers off)\n"
               "  record FILE [FORMAT]   record to FILE in the daemon's recording folder (csv|binary)\n"
               "  record-stop            close the recording\n"
               "  send JSON              send one raw request line\n"
               "  watch [--interval MS] [--count N]   live values in the terminal\n"
               "  listen [HOST:]PORT [--duration S]    receive telemetry, check seq gaps, print a summary\n"
               "Default socket: /run/aero2/aero2d.sock (or $AERO2_SOCKET).\n");
}

class Connection {
 public:
  explicit Connection(const std::string& path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path.size() >= sizeof addr.sun_path) throw std::runtime_error("socket path too long: " + path);
    std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
    if (fd_ < 0 || ::connect(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0) {
      throw std::runtime_error("cannot connect to " + path + ": " + std::strerror(errno) +
                               " (is aero2d running?)");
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

int print_reply(const nlohmann::json& reply) {
  std::printf("%s\n", reply.dump(2).c_str());
  return reply.value("ok", false) ? kExitOk : kExitErrorReply;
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

// Receives telemetry datagrams, parses each one and checks the sequence: the acceptance check for
// "telemetry at every tick arrives with no seq gaps".
int listen(const std::string& where, double duration_s) {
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
    std::fprintf(stderr, "aero2ctl: cannot resolve %s\n", where.c_str());
    return kExitUsage;
  }
  const int fd = ::socket(found->ai_family, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  const int rcvbuf = 8 << 20;
  setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
  if (fd < 0 || ::bind(fd, found->ai_addr, found->ai_addrlen) != 0) {
    std::fprintf(stderr, "aero2ctl: cannot bind %s: %s\n", where.c_str(), std::strerror(errno));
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
  std::printf("%s\n", summary.dump().c_str());
  return parse_errors == 0 && missing == 0 ? kExitOk : kExitErrorReply;
}

}  // namespace

int main(int argc, char** argv) {
  aero2::log::init("aero2ctl");  // problems on stderr; the replies are the product and go to stdout
  const char* socket_env = std::getenv("AERO2_SOCKET");
  std::string socket = socket_env != nullptr ? socket_env : "/run/aero2/aero2d.sock";
  std::vector<std::string> args;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--socket" && i + 1 < argc) {
      socket = argv[++i];
    } else if (a == "--help" || a == "-h") {
      usage(stdout);
      return kExitOk;
    } else {
      args.push_back(a);
    }
  }
  if (args.empty()) {
    usage(stderr);
    return kExitUsage;
  }
  const std::string& cmd = args[0];
  auto need = [&](std::size_t n) {
    if (args.size() < n + 1) {
      std::fprintf(stderr, "aero2ctl: %s needs %zu argument(s)\n", cmd.c_str(), n);
      std::exit(kExitUsage);
    }
  };
  try {
    if (cmd == "listen") {
      need(1);
      double duration = 0.0;
      for (std::size_t i = 2; i + 1 < args.size(); i += 2) {
        if (args[i] == "--duration") duration = std::stod(args[i + 1]);
      }
      return listen(args[1], duration);
    }
    if (cmd == "commission") {
      const bool yes = args.size() > 1 && args[1] == "--yes";
      return commission(socket, yes);
    }
    if (cmd == "watch") {
      int interval = 200;
      long count = 0;
      for (std::size_t i = 1; i + 1 < args.size(); i += 2) {
        if (args[i] == "--interval") interval = std::max(10, std::stoi(args[i + 1]));
        if (args[i] == "--count") count = std::stol(args[i + 1]);
      }
      return watch(socket, interval, count);
    }
    nlohmann::json req;
    std::string raw;
    if (cmd == "status") {
      req = {{"cmd", "status"}};
    } else if (cmd == "set-reference") {
      need(1);
      std::size_t used = 0;
      const double deg = std::stod(args[1], &used);
      if (used != args[1].size()) throw std::invalid_argument("not a number: " + args[1]);
      req = {{"cmd", "set_reference"}, {"deg", deg}};
    } else if (cmd == "select") {
      need(1);
      req = {{"cmd", "select"}, {"controller", args[1]}};
      if (args.size() > 2) {
        if (args[2] != "--force") throw std::invalid_argument("select NAME [--force], got " + args[2]);
        req["force"] = true;
      }
    } else if (cmd == "run-profile") {
      need(1);
      req = {{"cmd", "run_profile"}, {"name", args[1]}};
    } else if (cmd == "arm" || cmd == "disarm" || cmd == "stop" || cmd == "reset") {
      req = {{"cmd", cmd}};
    } else if (cmd == "record") {
      need(1);
      req = {{"cmd", "record"}, {"file", args[1]}};
      if (args.size() > 2) req["format"] = args[2];
    } else if (cmd == "record-stop") {
      req = {{"cmd", "record_stop"}};
    } else if (cmd == "send") {
      need(1);
      raw = args[1];
    } else {
      std::fprintf(stderr, "aero2ctl: unknown command '%s'\n", cmd.c_str());
      usage(stderr);
      return kExitUsage;
    }
    Connection c(socket);
    return print_reply(c.request(raw.empty() ? req.dump() : raw));
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "aero2ctl: bad argument: %s\n", e.what());
    return kExitUsage;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aero2ctl: %s\n", e.what());
    return kExitNoDaemon;
  }
}
