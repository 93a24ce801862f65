#include "aero2/daemon/telemetry_sender.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "aero2/daemon/bounded_number.hpp"

namespace aero2::daemon {

namespace {

constexpr double kRadToDeg = 180.0 / 3.141592653589793;

// Appends to a fixed buffer; remembers overflow instead of writing past the end.
class JsonWriter {
 public:
  JsonWriter(char* buf, std::size_t capacity) : buf_(buf), cap_(capacity) {}

  void raw(const char* text) noexcept { printf_append("%s", text); }
  void number(const char* key, double v, int precision = 6) noexcept {
    if (!std::isfinite(v)) return;  // JSON has no NaN: leave the field out
    comma();
    char text[kBoundedNumberChars];  // ±1e308 in exponent form: the datagram stays within its MTU
    format_bounded_number(text, sizeof text, v, precision);
    printf_append("\"%s\":%s", key, text);
  }
  void integer(const char* key, std::uint64_t v) noexcept {
    comma();
    printf_append("\"%s\":%llu", key, static_cast<unsigned long long>(v));
  }
  // Only for values from fixed vocabularies (controller names, states): no escaping needed, but quotes and
  // backslashes are refused so the output stays valid whatever a name holds.
  void string(const char* key, const char* v) noexcept {
    comma();
    printf_append("\"%s\":\"", key);
    for (const char* p = v; *p != '\0'; ++p) {
      const char c = (*p == '"' || *p == '\\' || static_cast<unsigned char>(*p) < 0x20) ? '_' : *p;
      printf_append("%c", c);
    }
    printf_append("\"");
  }
  void open(const char* key) noexcept {
    comma();
    printf_append("\"%s\":{", key);
    first_ = true;
  }
  void close() noexcept {
    printf_append("}");
    first_ = false;
  }
  void begin() noexcept {
    printf_append("{");
    first_ = true;
  }
  std::size_t finish() noexcept {
    close();
    return ok_ ? len_ : 0;
  }

 private:
  void comma() noexcept {
    if (!first_) printf_append(",");
    first_ = false;
  }
  void printf_append(const char* format, ...) noexcept __attribute__((format(printf, 2, 3))) {
    if (!ok_) return;
    va_list args;
    va_start(args, format);
    const int n = std::vsnprintf(buf_ + len_, cap_ - len_, format, args);
    va_end(args);
    if (n < 0 || static_cast<std::size_t>(n) >= cap_ - len_) {
      ok_ = false;
      return;
    }
    len_ += static_cast<std::size_t>(n);
  }

  char* buf_;
  std::size_t cap_;
  std::size_t len_ = 0;
  bool first_ = true;
  bool ok_ = true;
};

bool is_loopback(const sockaddr_storage& a) {
  if (a.ss_family == AF_INET)
    return (ntohl(reinterpret_cast<const sockaddr_in*>(&a)->sin_addr.s_addr) >> 24) == 127;
  if (a.ss_family == AF_INET6)
    return IN6_IS_ADDR_LOOPBACK(&reinterpret_cast<const sockaddr_in6*>(&a)->sin6_addr);
  return false;
}

}  // namespace

std::size_t encode_telemetry(const TelemetryItem& item, std::span<const std::string> controller_names,
                             char* buf, std::size_t capacity) noexcept {
  const rt::Sample& s = item.record.sample;
  JsonWriter w(buf, capacity);
  w.begin();
  w.number("timestamp", s.time_s, 6);
  w.open("aero2");
  w.integer("seq", item.seq);
  w.integer("tick", s.tick);
  w.number("pitch_deg", s.pitch_rad * kRadToDeg, 4);
  w.number("reference_deg", s.reference_rad * kRadToDeg, 4);
  w.number("voltage", s.voltage, 4);
  w.number("controller_voltage", s.controller_voltage, 4);
  w.number("truth_pitch_deg", s.truth_pitch_rad * kRadToDeg, 5);
  w.number("pitch_rate_deg_s", s.pitch_rate_rad_s * kRadToDeg, 4);
  w.number("motor0_current_a", s.motor_current_a[0], 4);
  w.number("motor1_current_a", s.motor_current_a[1], 4);
  const char* controller =
      s.controller_slot < controller_names.size() ? controller_names[s.controller_slot].c_str() : "?";
  w.string("controller", controller);
  w.integer("controller_slot", s.controller_slot);
  w.string("update", ctl::to_string(s.update_status));
  w.integer("safety_limited", s.safety_limited ? 1 : 0);  // the safety filter changed the voltage
  w.string("state", rt::to_string(s.state));
  w.integer("armed", s.state == rt::LoopState::armed ? 1 : 0);
  w.integer("amplifiers", item.amplifiers ? 1 : 0);
  w.string("fault", hal::to_string(s.fault));
  w.integer("final", item.record.final ? 1 : 0);
  w.open("loop");
  w.integer("seq", item.record.seq);
  w.number("wakeup_latency_us", static_cast<double>(item.record.wakeup_latency_us), 2);
  w.number("tick_us", static_cast<double>(item.record.tick_us), 2);
  w.number("read_us", static_cast<double>(s.read_us), 2);
  w.number("control_us", static_cast<double>(s.control_us), 2);
  w.number("write_us", static_cast<double>(s.write_us), 2);
  w.integer("controller_ran", s.controller_ran ? 1 : 0);
  w.integer("overruns", item.record.overruns);
  w.close();
  w.close();
  return w.finish();
}

TelemetrySender::TelemetrySender(const TelemetryParams& params, std::vector<std::string> controller_names)
    : params_(params),
      controller_names_(std::move(controller_names)),
      queue_(static_cast<std::size_t>(params.queue_capacity)) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  hints.ai_flags = AI_NUMERICSERV;
  addrinfo* found = nullptr;
  const std::string port = std::to_string(params.port);
  const int rc = getaddrinfo(params.host.c_str(), port.c_str(), &hints, &found);
  if (rc != 0) {
    throw std::runtime_error("telemetry: cannot resolve '" + params.host + "': " + gai_strerror(rc));
  }
  std::memcpy(&address_, found->ai_addr, found->ai_addrlen);
  address_len_ = found->ai_addrlen;
  const int family = found->ai_family;
  freeaddrinfo(found);
  socket_ = ::socket(family, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (socket_ < 0) throw std::runtime_error(std::string("telemetry: socket(): ") + std::strerror(errno));
  // A loopback destination gets a loopback source: bound explicitly, the socket is reachable from this
  // machine only (unbound, the first sendto would bind it to the wildcard address on a random port).
  if (is_loopback(address_)) {
    sockaddr_storage local{};
    std::memcpy(&local, &address_, sizeof local);
    if (family == AF_INET6) {
      reinterpret_cast<sockaddr_in6*>(&local)->sin6_port = 0;
    } else {
      reinterpret_cast<sockaddr_in*>(&local)->sin_port = 0;
    }
    if (::bind(socket_, reinterpret_cast<const sockaddr*>(&local), address_len_) != 0) {
      const int err = errno;
      ::close(socket_);
      socket_ = -1;
      throw std::runtime_error(std::string("telemetry: cannot bind to loopback: ") + std::strerror(err));
    }
  }
  const int sndbuf = 1 << 20;  // absorbs bursts when the sender thread was delayed
  setsockopt(socket_, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) throw std::runtime_error(std::string("telemetry: eventfd: ") + std::strerror(errno));
  destination_ = (family == AF_INET6 ? "[" + params.host + "]" : params.host) + ":" + port;
}

std::string TelemetrySender::source_address() const {
  sockaddr_storage local{};
  socklen_t len = sizeof local;
  if (::getsockname(socket_, reinterpret_cast<sockaddr*>(&local), &len) != 0) return "";
  char host[INET6_ADDRSTRLEN] = "";
  char text[INET6_ADDRSTRLEN + 16] = "";
  if (local.ss_family == AF_INET6) {
    const auto* a = reinterpret_cast<const sockaddr_in6*>(&local);
    ::inet_ntop(AF_INET6, &a->sin6_addr, host, sizeof host);
    std::snprintf(text, sizeof text, "[%s]:%u", host, static_cast<unsigned>(ntohs(a->sin6_port)));
  } else {
    const auto* a = reinterpret_cast<const sockaddr_in*>(&local);
    ::inet_ntop(AF_INET, &a->sin_addr, host, sizeof host);
    std::snprintf(text, sizeof text, "%s:%u", host, static_cast<unsigned>(ntohs(a->sin_port)));
  }
  return text;
}

TelemetrySender::~TelemetrySender() {
  stop();
  if (socket_ >= 0) ::close(socket_);
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

void TelemetrySender::start() {
  thread_.start("aero2-telemetry", [this] { run(); });
}

void TelemetrySender::offer(const rt::TickRecord& record, bool amplifiers) noexcept {
  if (!record.final && record.seq % static_cast<std::uint64_t>(params_.decimation) != 0) return;
  TelemetryItem item;
  item.record = record;
  item.seq = next_seq_++;
  item.amplifiers = amplifiers;
  counters_.store(&Counters::offered, next_seq_);
  if (!queue_.try_push(item)) counters_.add_single_writer(&Counters::queue_drops);
}

void TelemetrySender::send(const TelemetryItem& item) noexcept {
  char buf[1536];  // one Ethernet MTU: no IP fragmentation
  const std::size_t n = encode_telemetry(item, controller_names_, buf, sizeof buf);
  if (n == 0) {
    counters_.add(&Counters::send_errors);
    return;
  }
  const ssize_t rc = ::sendto(socket_, buf, n, MSG_DONTWAIT | MSG_NOSIGNAL,
                              reinterpret_cast<const sockaddr*>(&address_), address_len_);
  if (rc == static_cast<ssize_t>(n)) {
    counters_.add(&Counters::sent);
  } else if (rc < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS)) {
    counters_.add(&Counters::send_drops);
  } else {
    counters_.add(&Counters::send_errors);
  }
}

void TelemetrySender::run() noexcept {
  TelemetryItem item;
  for (;;) {
    bool any = false;
    while (queue_.try_pop(item)) {
      send(item);
      any = true;
    }
    if (!any) {
      if (stopping_.load(std::memory_order_acquire)) {
        // The producer has stopped before stopping_ was set: one last drain catches its final records.
        while (queue_.try_pop(item)) send(item);
        return;
      }
      // 4 ms (two ticks per wake-up): the queue holds seconds, and fewer wake-ups mean fewer interrupts and
      // context switches near the loop thread's deadline.
      pollfd wake{wake_fd_, POLLIN, 0};
      ::poll(&wake, 1, 4);
    }
  }
}

void TelemetrySender::stop() {
  if (!thread_.running()) return;
  stopping_.store(true, std::memory_order_release);
  const std::uint64_t one = 1;
  (void)!::write(wake_fd_, &one, sizeof one);  // ends the pause at once
  thread_.boost();
  thread_.join();
}

TelemetrySender::Counters TelemetrySender::counters() const noexcept {
  return counters_.snapshot();
}

}  // namespace aero2::daemon
