// Test harness for the real aero2d binary: a temp folder with a config, the daemon as a child process, a
// control-socket client and a UDP telemetry receiver on an ephemeral port. Everything is cleaned up (the
// child is killed if a test fails before it stops it).
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace aero2::test {

using Clock = std::chrono::steady_clock;

inline double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/aero2-daemon-test-XXXXXX";
    if (::mkdtemp(tmpl) == nullptr) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Receives telemetry datagrams on 127.0.0.1:<ephemeral> on its own thread (or not at all: `reading` false
// models a receiver that never reads).
class TelemetryReceiver {
 public:
  explicit TelemetryReceiver(bool reading = true, int rcvbuf = 8 << 20) {
    fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0)
      throw std::runtime_error("bind UDP");
    socklen_t len = sizeof addr;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    if (reading) thread_ = std::thread([this] { run(); });
  }
  ~TelemetryReceiver() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    ::close(fd_);
  }
  int port() const { return port_; }

  std::vector<nlohmann::json> datagrams() const {
    std::lock_guard lock(mutex_);
    return datagrams_;
  }
  std::size_t parse_errors() const { return parse_errors_.load(); }
  std::size_t count() const {
    std::lock_guard lock(mutex_);
    return datagrams_.size();
  }

 private:
  void run() {
    char buf[65536];
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) continue;
      auto j = nlohmann::json::parse(std::string_view(buf, static_cast<std::size_t>(n)), nullptr, false);
      if (j.is_discarded()) {
        ++parse_errors_;
        continue;
      }
      std::lock_guard lock(mutex_);
      datagrams_.push_back(std::move(j));
    }
  }

  int fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<std::size_t> parse_errors_{0};
  mutable std::mutex mutex_;
  std::vector<nlohmann::json> datagrams_;
  std::thread thread_;
};

// A newline-delimited JSON client of the control socket.
class ControlClient {
 public:
  explicit ControlClient(const std::filesystem::path& socket_path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, socket_path.c_str(), sizeof addr.sun_path - 1);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      ::close(fd_);
      throw std::runtime_error("connect " + socket_path.string() + ": " + std::strerror(errno));
    }
  }
  ~ControlClient() {
    if (fd_ >= 0) ::close(fd_);
  }
  ControlClient(const ControlClient&) = delete;
  ControlClient& operator=(const ControlClient&) = delete;

  void send_raw(const std::string& bytes) {
    std::size_t sent = 0;
    while (sent < bytes.size()) {
      const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) throw std::runtime_error("send failed");
      sent += static_cast<std::size_t>(n);
    }
  }
  // One reply line, or "" on timeout/EOF.
  std::string read_line(double timeout_s = 10.0) {
    const auto start = Clock::now();
    for (;;) {
      const auto nl = buffer_.find('\n');
      if (nl != std::string::npos) {
        std::string line = buffer_.substr(0, nl);
        buffer_.erase(0, nl + 1);
        return line;
      }
      const double left = timeout_s - seconds_since(start);
      if (left <= 0) return "";
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left * 1000) + 1) <= 0) return "";
      char buf[65536];
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) return "";
      buffer_.append(buf, static_cast<std::size_t>(n));
    }
  }
  bool at_eof(double timeout_s) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout_s * 1000)) <= 0) return false;
    char c;
    return ::recv(fd_, &c, 1, MSG_PEEK | MSG_DONTWAIT) == 0;
  }
  nlohmann::json request(const std::string& line, double timeout_s = 10.0) {
    send_raw(line + "\n");
    const std::string reply = read_line(timeout_s);
    if (reply.empty()) throw std::runtime_error("no reply to " + line.substr(0, 80));
    return nlohmann::json::parse(reply);
  }
  nlohmann::json request_json(const nlohmann::json& j, double timeout_s = 10.0) {
    return request(j.dump(), timeout_s);
  }
  int fd() const { return fd_; }

 private:
  int fd_ = -1;
  std::string buffer_;
};

struct DaemonOptions {
  std::string yaml;               // the whole configuration (the harness adds nothing)
  std::vector<std::string> args;  // after --config FILE
  // Child without CAP_SYS_NICE/CAP_IPC_LOCK, with RLIMIT_RTPRIO 0 and RLIMIT_MEMLOCK 64 KiB.
  bool drop_rt_privileges = false;
  std::vector<std::string> env;  // extra NAME=value entries
};

// The daemon as a child process with stdout/stderr captured to files in the temp folder.
class DaemonProcess {
 public:
  DaemonProcess(const TempDir& dir, const DaemonOptions& options) : dir_(dir.path()) {
    const auto config = dir_ / "aero2d.yaml";
    std::ofstream(config) << options.yaml;
    std::vector<std::string> argv_s{std::string(AERO2_BIN_DIR) + "/aero2d", "--config", config.string()};
    argv_s.insert(argv_s.end(), options.args.begin(), options.args.end());
    std::vector<char*> argv;
    for (auto& a : argv_s) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::vector<std::string> env_s;
    for (char** e = environ; *e != nullptr; ++e) env_s.emplace_back(*e);
    env_s.insert(env_s.end(), options.env.begin(), options.env.end());
    std::vector<char*> envp;
    for (auto& e : env_s) envp.push_back(e.data());
    envp.push_back(nullptr);
    const std::string out = (dir_ / "stdout.txt").string();
    const std::string err = (dir_ / "stderr.txt").string();
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      // Child: async-signal-safe calls only.
      const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      ::dup2(o, 1);
      ::dup2(e, 2);
      if (options.drop_rt_privileges) {
        // Dropped from the bounding set, the capabilities are gone after exec even for root.
        ::prctl(PR_CAPBSET_DROP, 23 /* CAP_SYS_NICE */, 0, 0, 0);
        ::prctl(PR_CAPBSET_DROP, 14 /* CAP_IPC_LOCK */, 0, 0, 0);
        rlimit rt{0, 0};
        ::setrlimit(RLIMIT_RTPRIO, &rt);
        rlimit mem{64 * 1024, 64 * 1024};
        ::setrlimit(RLIMIT_MEMLOCK, &mem);
      }
      ::execve(argv[0], argv.data(), envp.data());
      ::_exit(127);
    }
  }
  ~DaemonProcess() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      int status = 0;
      ::waitpid(pid_, &status, 0);
    }
  }
  DaemonProcess(const DaemonProcess&) = delete;
  DaemonProcess& operator=(const DaemonProcess&) = delete;

  pid_t pid() const { return pid_; }
  bool running() {
    if (exited_) return false;
    int status = 0;
    const pid_t r = ::waitpid(pid_, &status, WNOHANG);
    if (r == pid_) {
      exited_ = true;
      exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      return false;
    }
    return true;
  }
  // Waits until the control socket answers `status` (the daemon builds every controller first).
  bool wait_ready(const std::filesystem::path& socket, double timeout_s = 60.0) {
    const auto start = Clock::now();
    while (seconds_since(start) < timeout_s) {
      if (!running()) return false;
      try {
        ControlClient c(socket);
        if (c.request(R"({"cmd":"status"})", 5.0).value("ok", false)) return true;
      } catch (const std::exception&) {
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
  // Signals and measures the time until the process has been reaped.
  int terminate(int sig, double timeout_s, double& took_s) {
    const auto start = Clock::now();
    ::kill(pid_, sig);
    const int code = wait_exit(timeout_s);
    took_s = seconds_since(start);
    return code;
  }
  // Exit code, or -1 on timeout.
  int wait_exit(double timeout_s) {
    const auto start = Clock::now();
    while (seconds_since(start) < timeout_s) {
      if (!running()) return exit_code_;
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
    return -1;
  }
  std::string stdout_text() const { return read_text(dir_ / "stdout.txt"); }
  std::string stderr_text() const { return read_text(dir_ / "stderr.txt"); }
  // The final status line aero2d prints on stdout at exit.
  nlohmann::json final_status() const {
    const std::string out = stdout_text();
    const auto j = nlohmann::json::parse(out, nullptr, false);
    return j.is_discarded() ? nlohmann::json() : j;
  }

 private:
  std::filesystem::path dir_;
  pid_t pid_ = -1;
  bool exited_ = false;
  int exit_code_ = -1;
};

// A configuration for tests: the simulated plant, LQI, no real-time requirement (CI may lack privileges).
struct DaemonYaml {
  std::string control_socket;  // extra fields inside control_socket: {...}, e.g. ", idle_timeout_s: 1"
  std::string record;          // extra fields inside record: {...}
  std::string rt = "priority: 80, require: false";
  std::string extra;  // more top-level sections
};

inline std::string daemon_yaml(const TempDir& dir, int telemetry_port, const DaemonYaml& opt = {}) {
  std::ostringstream y;
  y << "controller: lqi\n"
    << "rt: {" << opt.rt << "}\n"
    << "telemetry: {enabled: true, host: 127.0.0.1, port: " << telemetry_port << ", decimation: 1}\n"
    << "control_socket: {path: " << (dir.path() / "ctl.sock").string() << ", max_clients: 16"
    << opt.control_socket << "}\n"
    << "record: {directory: " << dir.path().string() << opt.record << "}\n"
    << opt.extra;
  return y.str();
}

// Issue 30's bound, as docs/protocol.md states it ("Limits"): whatever clients, peers, files and scrapers do,
// aero2d exits within this many seconds of receiving `stop` or SIGTERM.
constexpr double kExitBoundS = 3.0;

// aero2ctl with `args`, its stdout and stderr together, and its exit code.
struct CtlRun {
  int code = -1;
  std::string out;
};
inline CtlRun run_aero2ctl(const std::filesystem::path& socket, const std::string& args) {
  const std::string cmd =
      std::string(AERO2_BIN_DIR) + "/aero2ctl --socket " + socket.string() + " " + args + " 2>&1";
  std::FILE* pipe = ::popen(cmd.c_str(), "r");
  if (pipe == nullptr) throw std::runtime_error("popen failed");
  CtlRun r;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, pipe) != nullptr) r.out += buf;
  const int status = ::pclose(pipe);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// A connection that pipelines `n` status requests and never reads a reply: within a fraction of a second
// its socket buffer is full and its unread replies reach the server's bound.
inline std::unique_ptr<ControlClient> non_reading_flooder(const std::filesystem::path& socket, int n = 2000) {
  auto c = std::make_unique<ControlClient>(socket);
  std::string flood;
  for (int k = 0; k < n; ++k) flood += "{\"cmd\":\"status\"}\n";
  try {
    c->send_raw(flood);
  } catch (...) {
  }
  return c;
}

// A TCP connection to 127.0.0.1:port that sends nothing (-1 when connect fails).
inline int silent_tcp_connection(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// A TCP port on 127.0.0.1 that nothing listens on now (the kernel's pick; free until someone binds it).
inline int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) throw std::runtime_error("bind");
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

struct HttpReply {
  int status = 0;
  std::string headers, body;
};

// GET path over HTTP/1.0 (the server closes after the reply). Throws when it cannot connect.
inline HttpReply http_get(int port, const std::string& path = "/metrics", double timeout_s = 10.0) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    const int err = errno;
    ::close(fd);
    throw std::runtime_error(std::string("connect: ") + std::strerror(err));
  }
  const std::string request = "GET " + path + " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
  (void)!::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string all;
  char buf[65536];
  const auto start = Clock::now();
  for (;;) {
    pollfd p{fd, POLLIN, 0};
    if (seconds_since(start) > timeout_s) break;
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    all.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  HttpReply r;
  const auto end = all.find("\r\n\r\n");
  if (end == std::string::npos) throw std::runtime_error("no HTTP header in: " + all.substr(0, 200));
  r.headers = all.substr(0, end);
  r.body = all.substr(end + 4);
  if (std::sscanf(r.headers.c_str(), "HTTP/1.%*d %d", &r.status) != 1) throw std::runtime_error("bad status");
  return r;
}

}  // namespace aero2::test
