// An emulated libhil: the HIL C functions the aero2 backend calls, with the same names and signatures
// (hal/include/aero2/hal/hil_api.hpp), backed by sim_backend's SimPlant. It lets the real backend be tested
// through dlopen on machines without Quanser's SDK or an Aero 2, records every call it receives, and injects
// faults. It is a test double: nothing here is Quanser code or a model of Quanser's USB protocol.
//
// Time. HIL calls carry no time, so the emulator keeps its own clock in control cycles of one base period:
// the first read after a hil_write_analog starts a new cycle, and the plant first advances one base period
// holding the voltages then on the motors. Writes before the first read (configure, activate) start no cycle,
// and the calls after a read in the same tick (the watchdog reload, the write, a safe-stop sequence) happen
// at that cycle's time. With the loop's read → write per tick this reproduces the sim backend's timing
// exactly (the sim backend advances at read(t_k) holding the voltage written at t_{k−1}). In the safe state
// the backend only reads, so the emulated clock stands still.
//
// Environment (read at hil_open):
//   AERO2_HIL_EMU_CONFIG=file.yaml   plant from its model:/plant: sections (the project's own parsers) and
//   the
//                                    base period from loop.base_period_ms; default: the design model, 2880
//                                    counts/rev, 2 ms
//   AERO2_HIL_EMU_PERIOD_MS=2        base period per control cycle (overrides the file)
//   AERO2_HIL_EMU_LOG=path           call log, one line per call (appended; flushed at every non-I/O call)
//   AERO2_HIL_EMU_LOG_READS=1        0: leave reads and watchdog reloads out of the log (still counted)
//   AERO2_HIL_EMU_RESISTANCE_OHM=36  motor current model i = u/R while the amplifier is on (36 Ω: the
//   manual's
//                                    18 V continuous draws its 0.5 A continuous)
//   AERO2_HIL_EMU_WATCHDOG_CLOCK=emulated|wall   the watchdog times out in emulated or in wall-clock time
//   Fault injection (N counts control cycles since hil_open):
//   AERO2_HIL_EMU_FAIL_OPEN=1                hil_open fails
//   AERO2_HIL_EMU_READ_ERROR_AFTER=N         every read fails from cycle N on
//   AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER=N    the watchdog expires at cycle N (as if the process had stalled)
//   AERO2_HIL_EMU_STUCK_ENCODER_AFTER=N      the pitch encoder keeps its count from cycle N on
//   AERO2_HIL_EMU_OVERCURRENT_AFTER=N        motor 0 draws AERO2_HIL_EMU_OVERCURRENT_A (default 3 A) more
//   AERO2_HIL_EMU_UNPLUG_AFTER=N             every call fails with "device disconnected" from cycle N on
//   Wiring faults and the person at the bench, for commissioning (aero2ctl commission, docs/bench.md):
//   AERO2_HIL_EMU_MOTOR1_REVERSED=1          motor 1 is wired the other way: +u1 pushes like −u1 should
//   AERO2_HIL_EMU_ENCODER_REVERSED=1         the pitch encoder counts the other way (A/B swapped); the rate
//                                            channel, derived from it by the board, too
//   AERO2_HIL_EMU_RATE_SCALE=1.0             the rate channel (other 14002) reads this × the true rate
//   AERO2_HIL_EMU_WATCHDOG_NEVER_EXPIRES=1   a watchdog that never times out (its reload always says running)
//   AERO2_HIL_EMU_HAND_LIFT_FILE=path        when this file appears (checked every 10 cycles), a hand lifts
//                                            the nose by AERO2_HIL_EMU_HAND_LIFT_DEG (20) and lowers it again
//                                            over AERO2_HIL_EMU_HAND_LIFT_S (2) emulated seconds, once
#include <time.h>
#include <unistd.h>

#include <cmath>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <numbers>
#include <optional>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/hal/hil_api.hpp"
#include "aero2/sim/plant_config.hpp"
#include "aero2/sim/plant_model.hpp"

using namespace aero2::hil;

#define AERO2_HIL_EXPORT extern "C" __attribute__((visibility("default")))

namespace {

enum : t_error {
  kErrOpenInjected = -10001,
  kErrReadInjected = -10002,
  kErrProtected = -10003,
  kErrDisconnected = -10004,
  kErrChannel = -10005,
  kErrCard = -10006,
  kErrBusy = -10007,
  kErrBoardType = -10008,
  kErrConfig = -10009,
  kErrWatchdogNotStarted = -10010,
};

constexpr std::uint64_t kNever = ~std::uint64_t{0};

std::uint64_t env_count(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return kNever;
  return std::strtoull(v, nullptr, 10);
}

double env_number(const char* name, double fallback) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return fallback;
  return std::strtod(v, nullptr);
}

double wall_now() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Options {
  std::string config_file;
  double period_s = 0.002;
  bool log_reads = true;
  double resistance_ohm = 36.0;
  bool wall_watchdog = false;
  bool fail_open = false;
  std::uint64_t read_error_after = kNever;
  std::uint64_t watchdog_expire_after = kNever;
  std::uint64_t stuck_encoder_after = kNever;
  std::uint64_t overcurrent_after = kNever;
  double overcurrent_a = 3.0;
  std::uint64_t unplug_after = kNever;
  // Commissioning: wiring faults and the hand at the bench.
  bool motor1_reversed = false;
  bool encoder_reversed = false;
  double rate_scale = 1.0;
  bool watchdog_never_expires = false;
  std::string hand_lift_file;
  double hand_lift_rad = 20.0 * std::numbers::pi / 180.0;
  double hand_lift_s = 2.0;
};

struct Board {
  Options opt;
  aero2::sim::PlantParams plant_params;
  std::optional<aero2::sim::SimPlant> plant;
  double time_s = 0.0;  // emulated
  std::uint64_t cycles = 0;
  bool any_read = false;         // a read has happened since hil_open
  bool pending_advance = false;  // a hil_write_analog since the last read: the next read starts a cycle

  double ao[2] = {0.0, 0.0};
  bool dout[2] = {false, false};
  double led[3] = {0.0, 0.0, 0.0};
  double ao_expire[2] = {0.0, 0.0};
  bool do_expire[2] = {false, false};
  double led_expire[3] = {1.0, 0.0, 0.0};
  bool expiration_configured = false;

  std::int32_t pitch_base = 0;   // noise-free count at the last hil_set_encoder_counts
  std::int32_t pitch_value = 0;  // the count it was set to
  std::int32_t other_encoders[4] = {0, 0, 0, 0};
  bool stuck = false;
  std::int32_t stuck_count = 0;
  std::int32_t last_pitch_count = 0;

  bool wd_running = false;
  bool wd_expired = false;
  double wd_timeout_s = 0.0;
  double wd_last_reload = 0.0;

  std::uint64_t calls_read = 0, calls_reload = 0, calls_write_analog = 0;

  double hand_start_s = -1.0;  // emulated time the hand lift began; < 0: not (yet)
};

std::mutex g_mutex;
std::optional<Board> g_board;
bool g_open = false;
FILE* g_log = nullptr;
std::string g_log_path;
std::uint64_t g_seq = 0;
std::string g_config_error;

// The value of t_card handed out: any non-null address identifies the one emulated board.
Card* card_handle() {
  return reinterpret_cast<Card*>(&g_board);
}

void log_line(bool flush, const char* format, ...) __attribute__((format(printf, 2, 3)));
void log_line(bool flush, const char* format, ...) {
  if (g_log == nullptr) return;
  const double t = g_board ? g_board->time_s : 0.0;
  std::fprintf(g_log, "%llu %.4f ", static_cast<unsigned long long>(g_seq++), t);
  va_list args;
  va_start(args, format);
  std::vfprintf(g_log, format, args);
  va_end(args);
  std::fputc('\n', g_log);
  if (flush) std::fflush(g_log);
}

// At every hil_open: the log named by the environment now (a process may open the board several times with
// different logs, and the library may stay loaded between them).
void open_log() {
  const char* env = std::getenv("AERO2_HIL_EMU_LOG");
  const std::string path = env != nullptr ? env : "";
  if (g_log != nullptr && path == g_log_path) return;
  if (g_log != nullptr) std::fclose(g_log);
  g_log = nullptr;
  g_log_path = path;
  if (path.empty()) return;
  g_log = std::fopen(path.c_str(), "a");
  static bool flush_at_exit = false;
  if (!flush_at_exit) {
    flush_at_exit = true;
    std::atexit([] {
      const std::lock_guard<std::mutex> lock(g_mutex);
      if (g_log != nullptr) std::fflush(g_log);
    });
  }
}

std::string list(const double* v, t_uint32 n) {
  std::string s;
  char buf[32];
  for (t_uint32 i = 0; i < n; ++i) {
    std::snprintf(buf, sizeof buf, "%s%.6f", i == 0 ? "" : ",", v[i]);
    s += buf;
  }
  return s;
}

template <typename T>
std::string list_int(const T* v, t_uint32 n) {
  std::string s;
  char buf[32];
  for (t_uint32 i = 0; i < n; ++i) {
    std::snprintf(buf, sizeof buf, "%s%lld", i == 0 ? "" : ",", static_cast<long long>(v[i]));
    s += buf;
  }
  return s;
}

bool valid(t_card card) {
  return g_open && card == card_handle();
}

double now_for_watchdog(const Board& b) {
  return b.opt.wall_watchdog ? wall_now() : b.time_s;
}

void expire_watchdog(Board& b, const char* why) {
  b.wd_expired = true;
  // The hardware puts the outputs into their expiration states and protects them until cleared.
  for (int i = 0; i < 2; ++i) {
    b.ao[i] = b.ao_expire[i];
    b.dout[i] = b.do_expire[i];
  }
  for (int i = 0; i < 3; ++i) b.led[i] = b.led_expire[i];
  log_line(true, "event watchdog_expired %s ao=%s do=%s led=%s", why, list(b.ao, 2).c_str(),
           list_int(b.dout, 2).c_str(), list(b.led, 3).c_str());
}

void check_watchdog(Board& b) {
  if (b.opt.watchdog_never_expires) return;
  if (b.wd_running && !b.wd_expired && now_for_watchdog(b) - b.wd_last_reload > b.wd_timeout_s + 1e-12) {
    expire_watchdog(b, "timeout");
  }
}

// One control cycle: the plant moves one base period holding the voltages now on the motors.
void advance(Board& b) {
  const double u0 = b.dout[0] ? b.ao[0] : 0.0;
  const double u1 = (b.dout[1] ? b.ao[1] : 0.0) * (b.opt.motor1_reversed ? -1.0 : 1.0);
  // Fans in opposition: the paper's u is (u0 − u1)/2, so u0 = u, u1 = −u gives u; motor 0 alone gives u/2.
  b.plant->advance(0.5 * (u0 - u1), b.opt.period_s);
  b.time_s += b.opt.period_s;
  ++b.cycles;
  if (b.cycles == b.opt.watchdog_expire_after && b.wd_running && !b.wd_expired)
    expire_watchdog(b, "injected");
  check_watchdog(b);
  if (b.cycles == b.opt.stuck_encoder_after) {
    b.stuck = true;
    b.stuck_count = b.last_pitch_count;
    log_line(true, "event stuck_encoder count=%d", static_cast<int>(b.stuck_count));
  }
  if (b.cycles == b.opt.overcurrent_after) log_line(true, "event overcurrent +%.3f A", b.opt.overcurrent_a);
  if (b.cycles == b.opt.read_error_after) log_line(true, "event read_errors_start");
  if (b.cycles == b.opt.unplug_after) log_line(true, "event unplugged");
  if (!b.opt.hand_lift_file.empty() && b.hand_start_s < 0.0 && b.cycles % 10 == 0 &&
      ::access(b.opt.hand_lift_file.c_str(), F_OK) == 0) {
    b.hand_start_s = b.time_s;
    log_line(true, "event hand_lift %.1f deg over %.2f s", b.opt.hand_lift_rad * 180.0 / std::numbers::pi,
             b.opt.hand_lift_s);
  }
}

// The hand's lift on top of the plant's own motion: a smooth bump A·sin²(π·τ/T) and its rate.
double hand_offset_rad(const Board& b) {
  const double tau = b.time_s - b.hand_start_s;
  if (b.hand_start_s < 0.0 || tau < 0.0 || tau > b.opt.hand_lift_s) return 0.0;
  const double s = std::sin(std::numbers::pi * tau / b.opt.hand_lift_s);
  return b.opt.hand_lift_rad * s * s;
}
double hand_rate_rad_s(const Board& b) {
  const double tau = b.time_s - b.hand_start_s;
  if (b.hand_start_s < 0.0 || tau < 0.0 || tau > b.opt.hand_lift_s) return 0.0;
  return b.opt.hand_lift_rad * std::numbers::pi / b.opt.hand_lift_s *
         std::sin(2.0 * std::numbers::pi * tau / b.opt.hand_lift_s);
}

// Every read call: the first one after a write starts the next control cycle.
void begin_read(Board& b) {
  if (b.pending_advance) advance(b);
  b.pending_advance = false;
  b.any_read = true;
}

bool unplugged(const Board& b) {
  return b.cycles >= b.opt.unplug_after;
}

// What every read call checks before it touches a channel, in the order the board reports it: the card, the
// unplugged device, an injected read error. Counts the read and starts the next cycle. Caller holds g_mutex.
t_error start_read(t_card card) {
  if (!valid(card)) return kErrCard;
  Board& b = *g_board;
  ++b.calls_read;
  begin_read(b);
  if (unplugged(b)) return kErrDisconnected;
  if (b.cycles >= b.opt.read_error_after) return kErrReadInjected;
  return 0;
}

std::int32_t noise_free_counts(const Board& b) {
  const double counts =
      b.plant->state().pitch_rad / (2.0 * std::numbers::pi) * b.plant_params.encoder_counts_per_rev;
  return static_cast<std::int32_t>(std::floor(counts));
}

Options read_options() {
  Options o;
  if (const char* f = std::getenv("AERO2_HIL_EMU_CONFIG")) o.config_file = f;
  const char* reads = std::getenv("AERO2_HIL_EMU_LOG_READS");
  o.log_reads = reads == nullptr || std::strcmp(reads, "0") != 0;
  o.resistance_ohm = env_number("AERO2_HIL_EMU_RESISTANCE_OHM", o.resistance_ohm);
  const char* clock = std::getenv("AERO2_HIL_EMU_WATCHDOG_CLOCK");
  o.wall_watchdog = clock != nullptr && std::strcmp(clock, "wall") == 0;
  const char* fail = std::getenv("AERO2_HIL_EMU_FAIL_OPEN");
  o.fail_open = fail != nullptr && std::strcmp(fail, "0") != 0 && *fail != '\0';
  o.read_error_after = env_count("AERO2_HIL_EMU_READ_ERROR_AFTER");
  o.watchdog_expire_after = env_count("AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER");
  o.stuck_encoder_after = env_count("AERO2_HIL_EMU_STUCK_ENCODER_AFTER");
  o.overcurrent_after = env_count("AERO2_HIL_EMU_OVERCURRENT_AFTER");
  o.overcurrent_a = env_number("AERO2_HIL_EMU_OVERCURRENT_A", o.overcurrent_a);
  o.unplug_after = env_count("AERO2_HIL_EMU_UNPLUG_AFTER");
  o.motor1_reversed = env_number("AERO2_HIL_EMU_MOTOR1_REVERSED", 0.0) != 0.0;
  o.encoder_reversed = env_number("AERO2_HIL_EMU_ENCODER_REVERSED", 0.0) != 0.0;
  o.rate_scale = env_number("AERO2_HIL_EMU_RATE_SCALE", 1.0);
  o.watchdog_never_expires = env_number("AERO2_HIL_EMU_WATCHDOG_NEVER_EXPIRES", 0.0) != 0.0;
  if (const char* f = std::getenv("AERO2_HIL_EMU_HAND_LIFT_FILE")) o.hand_lift_file = f;
  o.hand_lift_rad = env_number("AERO2_HIL_EMU_HAND_LIFT_DEG", 20.0) * std::numbers::pi / 180.0;
  o.hand_lift_s = env_number("AERO2_HIL_EMU_HAND_LIFT_S", 2.0);
  return o;
}

// The plant: the configuration file's model:/plant: sections through the project's own parsers, so an
// emulated run and a sim-backend run of the same file simulate the same bench.
bool load_plant(Board& b) {
  b.plant_params = aero2::sim::PlantParams{};
  b.plant_params.encoder_counts_per_rev = 2880;  // the Aero 2 manual
  if (!b.opt.config_file.empty()) {
    try {
      const auto doc = aero2::config::ConfigDocument::load_file(b.opt.config_file);
      const auto root = doc.root();
      const auto model = aero2::sim::parse_pitch_model(root.child_or_empty("model"));
      b.plant_params = aero2::sim::parse_plant(root.child_or_empty("plant"), model);
      b.opt.period_s = root.child_or_empty("loop").number("base_period_ms", 2.0) * 1e-3;
    } catch (const std::exception& e) {
      g_config_error = e.what();
      return false;
    }
  }
  b.opt.period_s = env_number("AERO2_HIL_EMU_PERIOD_MS", b.opt.period_s * 1e3) * 1e-3;
  b.plant.emplace(b.plant_params);
  b.plant->reset(aero2::sim::PlantState{}, 0.0);
  return true;
}

}  // namespace

AERO2_HIL_EXPORT t_error hil_open(const char* card_type, const char* card_identifier, t_card* card) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  open_log();
  const Options opt = read_options();
  t_error rc = 0;
  if (card == nullptr) {
    rc = kErrCard;
  } else if (g_open) {
    rc = kErrBusy;
  } else if (opt.fail_open) {
    rc = kErrOpenInjected;
  } else if (card_type == nullptr || std::strcmp(card_type, "quanser_aero2_usb") != 0) {
    rc = kErrBoardType;
  } else {
    g_board.emplace();
    g_board->opt = opt;
    if (!load_plant(*g_board)) {
      g_board.reset();
      rc = kErrConfig;
    }
  }
  if (rc == 0) {
    g_open = true;
    *card = card_handle();
  } else if (card != nullptr) {
    *card = nullptr;
  }
  log_line(true, "hil_open type=%s id=%s rc=%d", card_type != nullptr ? card_type : "(null)",
           card_identifier != nullptr ? card_identifier : "(null)", static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_close(t_card card) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (!valid(card)) {
    log_line(true, "hil_close rc=%d", static_cast<int>(kErrCard));
    return kErrCard;
  }
  Board& b = *g_board;
  log_line(true,
           "hil_close ao=%s do=%s led=%s wd_running=%d wd_expired=%d cycles=%llu reads=%llu reloads=%llu "
           "analog_writes=%llu rc=0",
           list(b.ao, 2).c_str(), list_int(b.dout, 2).c_str(), list(b.led, 3).c_str(), b.wd_running ? 1 : 0,
           b.wd_expired ? 1 : 0, static_cast<unsigned long long>(b.cycles),
           static_cast<unsigned long long>(b.calls_read), static_cast<unsigned long long>(b.calls_reload),
           static_cast<unsigned long long>(b.calls_write_analog));
  g_open = false;
  g_board.reset();
  return 0;
}

AERO2_HIL_EXPORT t_error hil_read_encoder(t_card card, const t_uint32 channels[], t_uint32 n,
                                          t_int32 buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = start_read(card);
  if (rc == 0) {
    Board& b = *g_board;
    for (t_uint32 i = 0; i < n && rc == 0; ++i) {
      if (channels[i] == aero2_channels::kPitchEncoder) {
        const double hand_counts =
            hand_offset_rad(b) / (2.0 * std::numbers::pi) * b.plant_params.encoder_counts_per_rev;
        std::int32_t c = b.plant->encoder_counts() + static_cast<std::int32_t>(std::lround(hand_counts));
        if (b.opt.encoder_reversed) c = -c;
        c = c - b.pitch_base + b.pitch_value;
        if (b.stuck) c = b.stuck_count;
        b.last_pitch_count = c;
        buffer[i] = c;
      } else if (channels[i] < 4) {
        buffer[i] = b.other_encoders[channels[i]];  // motor and yaw encoders are not modelled
      } else {
        rc = kErrChannel;
      }
    }
  }
  if (g_board && g_board->opt.log_reads) {
    log_line(false, "hil_read_encoder ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
             rc == 0 ? list_int(buffer, n).c_str() : "-", static_cast<int>(rc));
  }
  return rc;
}

AERO2_HIL_EXPORT t_error hil_read_analog(t_card card, const t_uint32 channels[], t_uint32 n,
                                         t_double buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = start_read(card);
  if (rc == 0) {
    Board& b = *g_board;
    for (t_uint32 i = 0; i < n && rc == 0; ++i) {
      const t_uint32 c = channels[i];
      if (c > 1) {
        rc = kErrChannel;
        break;
      }
      // A stand-in for the motor's current, not a motor model: i = u/R while the amplifier is enabled.
      double current = b.dout[c] ? b.ao[c] / b.opt.resistance_ohm : 0.0;
      if (c == 0 && b.cycles >= b.opt.overcurrent_after) current += b.opt.overcurrent_a;
      buffer[i] = current;
    }
  }
  if (g_board && g_board->opt.log_reads) {
    log_line(false, "hil_read_analog ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
             rc == 0 ? list(buffer, n).c_str() : "-", static_cast<int>(rc));
  }
  return rc;
}

AERO2_HIL_EXPORT t_error hil_read_other(t_card card, const t_uint32 channels[], t_uint32 n,
                                        t_double buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = start_read(card);
  if (rc == 0) {
    Board& b = *g_board;
    for (t_uint32 i = 0; i < n && rc == 0; ++i) {
      const t_uint32 c = channels[i];
      if (c == aero2_channels::kPitchRate) {
        // The true rate at the encoder's scaling (counts/s), unquantised.
        buffer[i] = (b.plant->state().rate_rad_s + hand_rate_rad_s(b)) / (2.0 * std::numbers::pi) *
                    b.plant_params.encoder_counts_per_rev * b.opt.rate_scale *
                    (b.opt.encoder_reversed ? -1.0 : 1.0);
      } else if (c == 14000 || c == 14001) {
        buffer[i] = 0.0;  // motor tachometers: not modelled
      } else {
        rc = kErrChannel;
      }
    }
  }
  if (g_board && g_board->opt.log_reads) {
    log_line(false, "hil_read_other ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
             rc == 0 ? list(buffer, n).c_str() : "-", static_cast<int>(rc));
  }
  return rc;
}

AERO2_HIL_EXPORT t_error hil_write_analog(t_card card, const t_uint32 channels[], t_uint32 n,
                                          const t_double buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = 0;
  if (!valid(card)) {
    rc = kErrCard;
  } else {
    Board& b = *g_board;
    ++b.calls_write_analog;
    for (t_uint32 i = 0; i < n; ++i) {
      if (channels[i] > 1) rc = kErrChannel;
    }
    if (rc == 0 && unplugged(b)) rc = kErrDisconnected;
    if (rc == 0 && b.wd_expired) rc = kErrProtected;
    if (rc == 0) {
      for (t_uint32 i = 0; i < n; ++i) b.ao[channels[i]] = buffer[i];
    }
    log_line(false, "hil_write_analog ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
             list(buffer, n).c_str(), static_cast<int>(rc));
    // The end of a control cycle, even when the write was refused: time goes on for the plant.
    if (b.any_read) b.pending_advance = true;
    return rc;
  }
  log_line(true, "hil_write_analog rc=%d", static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_write_digital(t_card card, const t_uint32 lines[], t_uint32 n,
                                           const t_boolean buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = 0;
  if (!valid(card)) {
    rc = kErrCard;
  } else {
    Board& b = *g_board;
    for (t_uint32 i = 0; i < n; ++i) {
      if (lines[i] > 1) rc = kErrChannel;
    }
    if (rc == 0 && unplugged(b)) rc = kErrDisconnected;
    if (rc == 0 && b.wd_expired) rc = kErrProtected;
    if (rc == 0) {
      for (t_uint32 i = 0; i < n; ++i) b.dout[lines[i]] = buffer[i] != 0;
    }
  }
  log_line(true, "hil_write_digital ch=%s v=%s rc=%d", list_int(lines, n).c_str(),
           list_int(buffer, n).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_write_other(t_card card, const t_uint32 channels[], t_uint32 n,
                                         const t_double buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = 0;
  if (!valid(card)) {
    rc = kErrCard;
  } else {
    Board& b = *g_board;
    for (t_uint32 i = 0; i < n; ++i) {
      if (channels[i] < aero2_channels::kLedRed || channels[i] > aero2_channels::kLedBlue) rc = kErrChannel;
    }
    if (rc == 0 && unplugged(b)) rc = kErrDisconnected;
    if (rc == 0 && b.wd_expired) rc = kErrProtected;
    if (rc == 0) {
      for (t_uint32 i = 0; i < n; ++i) b.led[channels[i] - aero2_channels::kLedRed] = buffer[i];
    }
  }
  log_line(true, "hil_write_other ch=%s v=%s rc=%d", list_int(channels, n).c_str(), list(buffer, n).c_str(),
           static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_set_encoder_counts(t_card card, const t_uint32 channels[], t_uint32 n,
                                                const t_int32 buffer[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = 0;
  if (!valid(card)) {
    rc = kErrCard;
  } else {
    Board& b = *g_board;
    for (t_uint32 i = 0; i < n; ++i) {
      if (channels[i] > 3) rc = kErrChannel;
    }
    if (rc == 0 && unplugged(b)) rc = kErrDisconnected;
    if (rc == 0) {
      for (t_uint32 i = 0; i < n; ++i) {
        if (channels[i] == aero2_channels::kPitchEncoder) {
          // Noise-free, so that zeroing does not draw from the noise sequence the sim backend also draws.
          b.pitch_base = b.opt.encoder_reversed ? -noise_free_counts(b) : noise_free_counts(b);
          b.pitch_value = buffer[i];
        } else {
          b.other_encoders[channels[i]] = buffer[i];
        }
      }
    }
  }
  log_line(true, "hil_set_encoder_counts ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
           list_int(buffer, n).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_watchdog_set_analog_expiration_state(t_card card, const t_uint32 channels[],
                                                                  t_uint32 n, const t_double voltages[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  for (t_uint32 i = 0; rc == 0 && i < n; ++i) {
    if (channels[i] > 1) rc = kErrChannel;
  }
  if (rc == 0) {
    for (t_uint32 i = 0; i < n; ++i) g_board->ao_expire[channels[i]] = voltages[i];
    g_board->expiration_configured = true;
  }
  log_line(true, "hil_watchdog_set_analog_expiration_state ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
           list(voltages, n).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_watchdog_set_digital_expiration_state(t_card card, const t_uint32 lines[],
                                                                   t_uint32 n,
                                                                   const t_digital_state states[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  for (t_uint32 i = 0; rc == 0 && i < n; ++i) {
    if (lines[i] > 1 || states[i] > DIGITAL_STATE_TRISTATE) rc = kErrChannel;
  }
  if (rc == 0) {
    // Tri-state counts as "amplifier disabled": the enable line is not driven high.
    for (t_uint32 i = 0; i < n; ++i) g_board->do_expire[lines[i]] = states[i] == DIGITAL_STATE_HIGH;
  }
  log_line(true, "hil_watchdog_set_digital_expiration_state ch=%s v=%s rc=%d", list_int(lines, n).c_str(),
           list_int(states, n).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_watchdog_set_other_expiration_state(t_card card, const t_uint32 channels[],
                                                                 t_uint32 n, const t_double values[]) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  for (t_uint32 i = 0; rc == 0 && i < n; ++i) {
    if (channels[i] < aero2_channels::kLedRed || channels[i] > aero2_channels::kLedBlue) rc = kErrChannel;
  }
  if (rc == 0) {
    for (t_uint32 i = 0; i < n; ++i) g_board->led_expire[channels[i] - aero2_channels::kLedRed] = values[i];
  }
  log_line(true, "hil_watchdog_set_other_expiration_state ch=%s v=%s rc=%d", list_int(channels, n).c_str(),
           list(values, n).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_watchdog_start(t_card card, t_double timeout_s) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  if (rc == 0 && unplugged(*g_board)) rc = kErrDisconnected;
  if (rc == 0) {
    Board& b = *g_board;
    b.wd_running = true;
    b.wd_expired = false;
    b.wd_timeout_s = timeout_s;
    b.wd_last_reload = now_for_watchdog(b);
  }
  log_line(true, "hil_watchdog_start timeout=%.6f rc=%d", timeout_s, static_cast<int>(rc));
  return rc;
}

#ifndef AERO2_HIL_EMU_OMIT_RELOAD
AERO2_HIL_EXPORT t_error hil_watchdog_reload(t_card card) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  if (rc == 0) {
    Board& b = *g_board;
    ++b.calls_reload;
    check_watchdog(b);
    if (unplugged(b)) {
      rc = kErrDisconnected;
    } else if (!b.wd_running) {
      rc = kErrWatchdogNotStarted;
    } else if (b.wd_expired) {
      rc = 0;  // had expired
    } else {
      b.wd_last_reload = now_for_watchdog(b);
      rc = 1;
    }
  }
  if (!g_board || g_board->opt.log_reads || rc != 1)
    log_line(rc != 1, "hil_watchdog_reload rc=%d", static_cast<int>(rc));
  return rc;
}
#endif

AERO2_HIL_EXPORT t_error hil_watchdog_stop(t_card card) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  if (rc == 0) g_board->wd_running = false;
  log_line(true, "hil_watchdog_stop rc=%d", static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_watchdog_clear(t_card card) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) ? 0 : kErrCard;
  if (rc == 0) g_board->wd_expired = false;  // outputs stay in their expiration states until written
  log_line(true, "hil_watchdog_clear rc=%d", static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_int msg_get_error_messageA(const char* /*locale*/, t_error code, char* buffer,
                                              std::size_t length) {
  if (buffer == nullptr || length == 0) return -1;
  const char* text = nullptr;
  switch (code) {
    case kErrOpenInjected:
      text = "emulated libhil: the board could not be opened (injected open failure)";
      break;
    case kErrReadInjected:
      text = "emulated libhil: a USB read transfer failed (injected read error)";
      break;
    case kErrProtected:
      text = "emulated libhil: the watchdog has expired; outputs are protected until hil_watchdog_clear";
      break;
    case kErrDisconnected:
      text = "emulated libhil: the device was disconnected (injected unplug)";
      break;
    case kErrChannel:
      text = "emulated libhil: invalid channel for quanser_aero2_usb";
      break;
    case kErrCard:
      text = "emulated libhil: invalid card handle (the board is not open)";
      break;
    case kErrBusy:
      text = "emulated libhil: the board is already open";
      break;
    case kErrBoardType:
      text = "emulated libhil: unknown board type (only quanser_aero2_usb is emulated)";
      break;
    case kErrWatchdogNotStarted:
      text = "emulated libhil: the watchdog was not started";
      break;
    case kErrConfig: {
      const std::lock_guard<std::mutex> lock(g_mutex);
      std::snprintf(buffer, length, "emulated libhil: AERO2_HIL_EMU_CONFIG could not be read: %s",
                    g_config_error.c_str());
      return 0;
    }
    default:
      break;
  }
  if (text == nullptr) {
    std::snprintf(buffer, length, "emulated libhil: unknown error %d", static_cast<int>(code));
    return -1;
  }
  std::snprintf(buffer, length, "%s", text);
  return 0;
}
