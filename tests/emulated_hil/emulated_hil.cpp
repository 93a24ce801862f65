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
//   AERO2_HIL_EMU_TRANSACTION_US=0   every call that talks to the board takes this long (a USB round trip;
//                                    the reader task's samples arrive this long after the board's clock edge)
//   AERO2_HIL_EMU_TRANSACTION_WAIT=spin|sleep   spin (default): the call busy-waits exactly that long;
//                                    sleep: it sleeps, and the scheduler's wake-up latency comes on top (as a
//                                    transfer that blocks in the kernel would)
//   AERO2_HIL_EMU_BOARD_CLOCK_SCALE=1   the board's clock rate relative to CLOCK_MONOTONIC (1.05: 5 % fast),
//                                    for the reader task (hil_task_*)
//   AERO2_HIL_EMU_WATCHDOG_EXPIRED_AT_OPEN=1  the board opens with its watchdog expired, as a killed run
//                                    leaves it: outputs protected until hil_watchdog_clear
//   AERO2_HIL_EMU_LOCK_NAME=name     the board lock: hil_open takes the POSIX named semaphore /name
//                                    (/dev/shm/sem.name), hil_close gives it back and removes it; a process
//                                    killed with the board open leaves it taken, and the next hil_open fails
//                                    "the board is already open" (HIL's lock, as a third-party driver
//                                    documents it). Unset: no lock (tests run in parallel)
//
// The accelerometer (other inputs 4000..4002, m/s², the beam's x, y, z): the specific force of gravity in
// the beam's frame, x along the beam (positive towards the end that positive pitch lifts), z up when level:
// (g·sin θ, 0, g·cos θ) with θ the beam's absolute pitch = the plant's pitch + the hand's lift +
// AERO2_HIL_EMU_REST_TILT_DEG (a beam that rests this far off level: the encoder counts from where it rests,
// the accelerometer sees the tilt). Reads of only IMU channels start no control cycle (the level check at
// configure reads them before the loop).
//   AERO2_HIL_EMU_REST_TILT_DEG=0    the rest position's tilt from level
//   AERO2_HIL_EMU_NO_ACCEL=1         the accelerometer channels are refused (invalid channel)
//
// Transactions. Every call is counted per control cycle in three classes: read (hil_read, hil_read_*,
// hil_task_read), write (hil_write, hil_write_*) and other (watchdog, encoder reset, ...). hil_close logs
// the largest count of each class in any completed cycle. hil_read/hil_write log one line per channel kind
// they carry, named like the single-kind call, with via=hil_read / via=hil_write.
//
// Reader task (hil_task_create_reader/start/read): the board's clock is CLOCK_MONOTONIC scaled by
// AERO2_HIL_EMU_BOARD_CLOCK_SCALE; sample i is taken at start + (i+1)/f and readable a transaction later;
// hil_task_read blocks for it. The buffer holds samples_in_buffer samples; with
// BUFFER_MODE_OVERWRITE_ON_OVERFLOW older ones are overwritten and counted (hil_task_get_buffer_overflows),
// with the default BUFFER_MODE_ERROR_ON_OVERFLOW a full buffer is an error. The plant moves one board period
// per sample, skipped ones included.
//   Fault injection (N counts control cycles since hil_open):
//   AERO2_HIL_EMU_FAIL_OPEN=1                hil_open fails
//   AERO2_HIL_EMU_READ_ERROR_AFTER=N         every read fails from cycle N on
//   AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER=N    the watchdog expires at cycle N (as if the process had stalled)
//   AERO2_HIL_EMU_STUCK_ENCODER_AFTER=N      the pitch encoder keeps its count from cycle N on
//   AERO2_HIL_EMU_OVERCURRENT_AFTER=N        motor 0 draws AERO2_HIL_EMU_OVERCURRENT_A (default 3 A) more
//   AERO2_HIL_EMU_UNPLUG_AFTER=N             every call fails with "device disconnected" from cycle N on
//   AERO2_HIL_EMU_CURRENT_SPIKE_AT=N         motor 0 draws AERO2_HIL_EMU_OVERCURRENT_A more in cycle N only
//   (one
//                                            sample, e.g. PWM ripple or a commutation spike read by the ADC)
//   AERO2_HIL_EMU_RATE_LAG_MS=0              the rate channel (other 14002) reads the rate this long ago (the
//                                            board's filter), rounded to whole cycles
//   Refusals a real board may answer with (hil.h):
//   AERO2_HIL_EMU_EXPIRY_REFUSES_READS=1     after a watchdog expiry every read is refused too ("prevents
//                                            further access to the hardware") until hil_watchdog_clear
//   AERO2_HIL_EMU_NO_HIL_WRITE=1             hil_write is not supported (QERR_HIL_WRITE_NOT_SUPPORTED)
//   AERO2_HIL_EMU_NO_OTHER_EXPIRATION=1      hil_watchdog_set_other_expiration_state is not supported
//   AERO2_HIL_EMU_CLEAR_FAILS=1              hil_watchdog_clear fails with an error other than "nothing to
//                                            clear"
//   Wiring faults and the person at the bench, for commissioning (aero2ctl commission, docs/bench.md):
//   AERO2_HIL_EMU_MOTOR1_REVERSED=1          motor 1 is wired the other way: +u1 pushes like −u1 should
//   AERO2_HIL_EMU_ENCODER_REVERSED=1         the pitch encoder counts the other way (A/B swapped); the rate
//                                            channel, derived from it by the board, too
//   AERO2_HIL_EMU_RATE_SCALE=1.0             the rate channel (other 14002) reads this × the true rate
//   AERO2_HIL_EMU_WATCHDOG_NEVER_EXPIRES=1   a watchdog that never times out (its reload always says running)
//   AERO2_HIL_EMU_HAND_LIFT_FILE=path        when this file appears (checked every 10 cycles), a hand lifts
//                                            the nose by AERO2_HIL_EMU_HAND_LIFT_DEG (20) and lowers it again
//                                            over AERO2_HIL_EMU_HAND_LIFT_S (2) emulated seconds, once
#include <fcntl.h>
#include <semaphore.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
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
#include "emulated_hil_errors.hpp"

using namespace aero2::hil;
using namespace aero2::hil_emu;

#define AERO2_HIL_EXPORT extern "C" __attribute__((visibility("default")))

namespace {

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

// Waits until CLOCK_MONOTONIC reaches t: sleeps to spin_s before it, then spins, so that the emulated
// latency is what was asked for and not the scheduler's wake-up latency on top (spin_s large: all spin).
void wait_until(double t, double spin_s = 100e-6) {
  const double kSpin = spin_s;
  const double sleep_to = t - kSpin;
  if (sleep_to > wall_now()) {
    timespec ts{};
    ts.tv_sec = static_cast<time_t>(sleep_to);
    ts.tv_nsec = static_cast<long>((sleep_to - static_cast<double>(ts.tv_sec)) * 1e9);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
  }
  while (wall_now() < t) {
  }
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
  double transaction_s = 0.0;
  bool transaction_sleeps = false;
  double board_clock_scale = 1.0;
  bool watchdog_expired_at_open = false;
  std::string lock_name;
  double rest_tilt_rad = 0.0;
  bool no_accel = false;
  std::uint64_t current_spike_at = kNever;
  double rate_lag_s = 0.0;
  bool expiry_refuses_reads = false;
  bool no_hil_write = false;
  bool no_other_expiration = false;
  bool clear_fails = false;
};

// Transactions per control cycle, by class.
enum CallClass : int { kReadClass = 0, kWriteClass = 1, kOtherClass = 2 };

// The reader task (one per board).
struct ReaderTask {
  t_uint32 buffer = 1;
  t_buffer_overflow_mode mode = BUFFER_MODE_ERROR_ON_OVERFLOW;
  t_uint32 analog[2] = {0, 0}, encoder[4] = {0, 0, 0, 0}, other[4] = {0, 0, 0, 0};
  t_uint32 n_analog = 0, n_encoder = 0, n_other = 0;
  bool running = false;
  double t0 = 0.0;           // CLOCK_MONOTONIC at hil_task_start
  double period_wall = 0.0;  // one board period in CLOCK_MONOTONIC seconds
  std::uint64_t cycle0 = 0;  // the plant's cycle count at hil_task_start
  std::uint64_t next_unread = 0;
  std::uint64_t overflows = 0;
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
  std::uint64_t transactions = 0;
  std::uint64_t cycle_calls[3] = {0, 0, 0};      // in the current cycle
  std::uint64_t max_cycle_calls[3] = {0, 0, 0};  // over the completed cycles
  std::uint64_t tallied_cycles = 0;

  std::optional<ReaderTask> task;
  std::uint64_t task_overflows = 0;  // over every task since hil_open

  // The true rate (counts/s) at the end of each of the last cycles, for AERO2_HIL_EMU_RATE_LAG_MS.
  std::array<double, 256> rate_history{};
  sem_t* lock = nullptr;  // AERO2_HIL_EMU_LOCK_NAME, taken while open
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

double hand_rate_rad_s(const Board& b);

// The true pitch rate at the encoder's scaling (counts/s), unquantised: the plant's and the hand's.
double true_rate_counts_s(const Board& b) {
  return (b.plant->state().rate_rad_s + hand_rate_rad_s(b)) / (2.0 * std::numbers::pi) *
         b.plant_params.encoder_counts_per_rev;
}

// One control cycle: the plant moves one base period holding the voltages now on the motors.
void advance(Board& b) {
  for (int c = 0; c < 3; ++c) {
    b.max_cycle_calls[c] = std::max(b.max_cycle_calls[c], b.cycle_calls[c]);
    b.cycle_calls[c] = 0;
  }
  ++b.tallied_cycles;
  const double u0 = b.dout[0] ? b.ao[0] : 0.0;
  const double u1 = (b.dout[1] ? b.ao[1] : 0.0) * (b.opt.motor1_reversed ? -1.0 : 1.0);
  // Fans in opposition: the paper's u is (u0 − u1)/2, so u0 = u, u1 = −u gives u; motor 0 alone gives u/2.
  b.plant->advance(0.5 * (u0 - u1), b.opt.period_s);
  b.time_s += b.opt.period_s;
  ++b.cycles;
  b.rate_history[b.cycles % b.rate_history.size()] = true_rate_counts_s(b);
  if (b.cycles == b.opt.watchdog_expire_after && b.wd_running && !b.wd_expired)
    expire_watchdog(b, "injected");
  check_watchdog(b);
  if (b.cycles == b.opt.stuck_encoder_after) {
    b.stuck = true;
    b.stuck_count = b.last_pitch_count;
    log_line(true, "event stuck_encoder count=%d", static_cast<int>(b.stuck_count));
  }
  if (b.cycles == b.opt.overcurrent_after) log_line(true, "event overcurrent +%.3f A", b.opt.overcurrent_a);
  if (b.cycles == b.opt.current_spike_at) log_line(true, "event current_spike +%.3f A", b.opt.overcurrent_a);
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
  if (!b.any_read) {
    for (auto& c : b.cycle_calls) c = 0;  // set-up calls belong to no cycle
  }
  if (b.pending_advance) advance(b);
  b.pending_advance = false;
  b.any_read = true;
}

// One call to the board: counted in its class (in the current cycle) and, when configured, as long as a USB
// round trip. Called without g_mutex held (the wait) — see count_call for the count.
void transaction_wait() {
  double latency = 0.0;
  bool sleeps = false;
  {
    const std::lock_guard<std::mutex> lock(g_mutex);
    if (g_board) {
      latency = g_board->opt.transaction_s;
      sleeps = g_board->opt.transaction_sleeps;
    }
  }
  if (latency > 0.0) {
    const double now = wall_now();
    if (sleeps) {
      const double t = now + latency;
      timespec ts{};
      ts.tv_sec = static_cast<time_t>(t);
      ts.tv_nsec = static_cast<long>((t - static_cast<double>(ts.tv_sec)) * 1e9);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
      }
    } else {
      wait_until(now + latency, latency + 1.0);  // all spin
    }
  }
}

// Caller holds g_mutex.
void count_call(Board& b, CallClass c) {
  ++b.transactions;
  ++b.cycle_calls[c];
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
  count_call(b, kReadClass);
  if (unplugged(b)) return kErrDisconnected;
  if (b.cycles >= b.opt.read_error_after) return kErrReadInjected;
  if (b.wd_expired && b.opt.expiry_refuses_reads) return kErrProtected;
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
  o.transaction_s = env_number("AERO2_HIL_EMU_TRANSACTION_US", 0.0) * 1e-6;
  const char* wait = std::getenv("AERO2_HIL_EMU_TRANSACTION_WAIT");
  o.transaction_sleeps = wait != nullptr && std::strcmp(wait, "sleep") == 0;
  o.board_clock_scale = env_number("AERO2_HIL_EMU_BOARD_CLOCK_SCALE", 1.0);
  if (!(o.board_clock_scale > 0.0)) o.board_clock_scale = 1.0;
  const char* expired = std::getenv("AERO2_HIL_EMU_WATCHDOG_EXPIRED_AT_OPEN");
  o.watchdog_expired_at_open = expired != nullptr && *expired != '\0' && std::strcmp(expired, "0") != 0;
  if (const char* l = std::getenv("AERO2_HIL_EMU_LOCK_NAME")) o.lock_name = l;
  o.rest_tilt_rad = env_number("AERO2_HIL_EMU_REST_TILT_DEG", 0.0) * std::numbers::pi / 180.0;
  o.no_accel = env_number("AERO2_HIL_EMU_NO_ACCEL", 0.0) != 0.0;
  o.current_spike_at = env_count("AERO2_HIL_EMU_CURRENT_SPIKE_AT");
  o.rate_lag_s = env_number("AERO2_HIL_EMU_RATE_LAG_MS", 0.0) * 1e-3;
  o.expiry_refuses_reads = env_number("AERO2_HIL_EMU_EXPIRY_REFUSES_READS", 0.0) != 0.0;
  o.no_hil_write = env_number("AERO2_HIL_EMU_NO_HIL_WRITE", 0.0) != 0.0;
  o.no_other_expiration = env_number("AERO2_HIL_EMU_NO_OTHER_EXPIRATION", 0.0) != 0.0;
  o.clear_fails = env_number("AERO2_HIL_EMU_CLEAR_FAILS", 0.0) != 0.0;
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

// The board lock (AERO2_HIL_EMU_LOCK_NAME): a named semaphore of value 1, taken at hil_open.
sem_t* g_lock = nullptr;
bool take_lock(const std::string& name, t_error& rc) {
  const std::string path = "/" + name;
  sem_t* s = sem_open(path.c_str(), O_CREAT, 0660, 1);
  if (s == SEM_FAILED) {
    rc = kErrBusy;
    return false;
  }
  if (sem_trywait(s) != 0) {
    sem_close(s);
    rc = kErrBusy;
    return false;
  }
  g_lock = s;
  return true;
}
void release_lock(sem_t*& s, const std::string& name) {
  if (s == nullptr) return;
  sem_post(s);
  sem_close(s);
  sem_unlink(("/" + name).c_str());
  s = nullptr;
  g_lock = nullptr;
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
  } else if (!opt.lock_name.empty() && !take_lock(opt.lock_name, rc)) {
    // rc says why: held (by a live process or one killed while it held it) or not creatable.
  } else {
    g_board.emplace();
    g_board->opt = opt;
    if (!opt.lock_name.empty()) g_board->lock = g_lock;
    if (!load_plant(*g_board)) {
      release_lock(g_board->lock, opt.lock_name);
      g_board.reset();
      rc = kErrConfig;
    } else if (opt.watchdog_expired_at_open) {
      // As a run killed with its watchdog running leaves the board: expired, outputs in their expiration
      // states and protected until hil_watchdog_clear.
      g_board->wd_expired = true;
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
           "analog_writes=%llu transactions=%llu tallied_cycles=%llu max_reads_per_cycle=%llu "
           "max_writes_per_cycle=%llu max_other_per_cycle=%llu task_overflows=%llu rc=0",
           list(b.ao, 2).c_str(), list_int(b.dout, 2).c_str(), list(b.led, 3).c_str(), b.wd_running ? 1 : 0,
           b.wd_expired ? 1 : 0, static_cast<unsigned long long>(b.cycles),
           static_cast<unsigned long long>(b.calls_read), static_cast<unsigned long long>(b.calls_reload),
           static_cast<unsigned long long>(b.calls_write_analog),
           static_cast<unsigned long long>(b.transactions), static_cast<unsigned long long>(b.tallied_cycles),
           static_cast<unsigned long long>(b.max_cycle_calls[kReadClass]),
           static_cast<unsigned long long>(b.max_cycle_calls[kWriteClass]),
           static_cast<unsigned long long>(b.max_cycle_calls[kOtherClass]),
           static_cast<unsigned long long>(b.task_overflows));
  release_lock(b.lock, b.opt.lock_name);
  g_open = false;
  g_board.reset();
  return 0;
}

namespace {

// The input and output channels of the Aero 2, one kind at a time. Caller holds g_mutex and has checked the
// card; the read ones have passed start_read.
t_error fill_encoders(Board& b, const t_uint32 channels[], t_uint32 n, t_int32 buffer[]) {
  for (t_uint32 i = 0; i < n; ++i) {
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
      return kErrChannel;
    }
  }
  return 0;
}

t_error fill_analog(Board& b, const t_uint32 channels[], t_uint32 n, t_double buffer[]) {
  for (t_uint32 i = 0; i < n; ++i) {
    const t_uint32 c = channels[i];
    if (c > 1) return kErrChannel;
    // A stand-in for the motor's current, not a motor model: i = u/R while the amplifier is enabled.
    double current = b.dout[c] ? b.ao[c] / b.opt.resistance_ohm : 0.0;
    if (c == 0 && (b.cycles >= b.opt.overcurrent_after || b.cycles == b.opt.current_spike_at))
      current += b.opt.overcurrent_a;
    buffer[i] = current;
  }
  return 0;
}

t_error fill_other(Board& b, const t_uint32 channels[], t_uint32 n, t_double buffer[]) {
  for (t_uint32 i = 0; i < n; ++i) {
    const t_uint32 c = channels[i];
    if (c == aero2_channels::kPitchRate) {
      // The true rate at the encoder's scaling (counts/s), unquantised; AERO2_HIL_EMU_RATE_LAG_MS ago.
      const auto lag = static_cast<std::uint64_t>(std::lround(b.opt.rate_lag_s / b.opt.period_s));
      const double rate = lag > 0 && lag < b.rate_history.size() && b.cycles >= lag
                              ? b.rate_history[(b.cycles - lag) % b.rate_history.size()]
                              : true_rate_counts_s(b);
      buffer[i] = rate * b.opt.rate_scale * (b.opt.encoder_reversed ? -1.0 : 1.0);
    } else if (c >= aero2_channels::kAccelX && c <= aero2_channels::kAccelZ && !b.opt.no_accel) {
      // The specific force of gravity in the beam's frame (x along the beam, z up when level).
      const double theta = b.plant->state().pitch_rad + hand_offset_rad(b) + b.opt.rest_tilt_rad;
      constexpr double kG = 9.80665;
      const double f[3] = {kG * std::sin(theta), 0.0, kG * std::cos(theta)};
      buffer[i] = f[c - aero2_channels::kAccelX];
    } else if (c == 14000 || c == 14001) {
      buffer[i] = 0.0;  // motor tachometers: not modelled
    } else {
      return kErrChannel;
    }
  }
  return 0;
}

void log_read_encoders(const t_uint32 channels[], t_uint32 n, const t_int32 buffer[], t_error rc,
                       const char* via) {
  if (g_board && g_board->opt.log_reads) {
    log_line(false, "hil_read_encoder ch=%s v=%s%s rc=%d", list_int(channels, n).c_str(),
             rc == 0 ? list_int(buffer, n).c_str() : "-", via, static_cast<int>(rc));
  }
}

void log_read_doubles(const char* name, const t_uint32 channels[], t_uint32 n, const t_double buffer[],
                      t_error rc, const char* via) {
  if (g_board && g_board->opt.log_reads) {
    log_line(false, "%s ch=%s v=%s%s rc=%d", name, list_int(channels, n).c_str(),
             rc == 0 ? list(buffer, n).c_str() : "-", via, static_cast<int>(rc));
  }
}

// Output channel checks, then the state that refuses writes; 0 when the write may go ahead.
t_error check_outputs(const Board& b, const t_uint32 analog[], t_uint32 na, const t_uint32 digital[],
                      t_uint32 nd, const t_uint32 other[], t_uint32 no) {
  for (t_uint32 i = 0; i < na; ++i) {
    if (analog[i] > 1) return kErrChannel;
  }
  for (t_uint32 i = 0; i < nd; ++i) {
    if (digital[i] > 1) return kErrChannel;
  }
  for (t_uint32 i = 0; i < no; ++i) {
    if (other[i] < aero2_channels::kLedRed || other[i] > aero2_channels::kLedBlue) return kErrChannel;
  }
  if (unplugged(b)) return kErrDisconnected;
  if (b.wd_expired) return kErrProtected;
  return 0;
}

void apply_outputs(Board& b, const t_uint32 analog[], t_uint32 na, const t_double av[],
                   const t_uint32 digital[], t_uint32 nd, const t_boolean dv[], const t_uint32 other[],
                   t_uint32 no, const t_double ov[]) {
  for (t_uint32 i = 0; i < na; ++i) b.ao[analog[i]] = av[i];
  for (t_uint32 i = 0; i < nd; ++i) b.dout[digital[i]] = dv[i] != 0;
  for (t_uint32 i = 0; i < no; ++i) b.led[other[i] - aero2_channels::kLedRed] = ov[i];
}

}  // namespace

AERO2_HIL_EXPORT t_error hil_read_encoder(t_card card, const t_uint32 channels[], t_uint32 n,
                                          t_int32 buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = start_read(card);
  if (rc == 0) rc = fill_encoders(*g_board, channels, n, buffer);
  log_read_encoders(channels, n, buffer, rc, "");
  return rc;
}

AERO2_HIL_EXPORT t_error hil_read_analog(t_card card, const t_uint32 channels[], t_uint32 n,
                                         t_double buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = start_read(card);
  if (rc == 0) rc = fill_analog(*g_board, channels, n, buffer);
  log_read_doubles("hil_read_analog", channels, n, buffer, rc, "");
  return rc;
}

AERO2_HIL_EXPORT t_error hil_read_other(t_card card, const t_uint32 channels[], t_uint32 n,
                                        t_double buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  // The IMU alone (the level check at configure) is no control cycle's read: it starts none.
  bool imu_only = n > 0;
  for (t_uint32 i = 0; i < n; ++i) imu_only = imu_only && channels[i] >= 3000 && channels[i] <= 4002;
  t_error rc = kErrCard;
  if (imu_only && valid(card)) {
    Board& b = *g_board;
    ++b.calls_read;
    count_call(b, kReadClass);
    rc = unplugged(b) ? kErrDisconnected : 0;
    if (rc == 0 && b.wd_expired && b.opt.expiry_refuses_reads) rc = kErrProtected;
  } else {
    rc = start_read(card);
  }
  if (rc == 0) rc = fill_other(*g_board, channels, n, buffer);
  log_read_doubles("hil_read_other", channels, n, buffer, rc, "");
  return rc;
}

// All input kinds in one transaction (the Aero 2 has no digital inputs that the backend reads).
AERO2_HIL_EXPORT t_error hil_read(t_card card, const t_uint32 analog_channels[], t_uint32 num_analog,
                                  const t_uint32 encoder_channels[], t_uint32 num_encoder,
                                  const t_uint32 /*digital_lines*/[], t_uint32 num_digital,
                                  const t_uint32 other_channels[], t_uint32 num_other,
                                  t_double analog_buffer[], t_int32 encoder_buffer[],
                                  t_boolean /*digital_buffer*/[], t_double other_buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = start_read(card);
  if (rc == 0 && num_digital != 0) rc = kErrChannel;
  if (rc == 0) rc = fill_analog(*g_board, analog_channels, num_analog, analog_buffer);
  if (rc == 0) rc = fill_encoders(*g_board, encoder_channels, num_encoder, encoder_buffer);
  if (rc == 0) rc = fill_other(*g_board, other_channels, num_other, other_buffer);
  if (num_encoder > 0) log_read_encoders(encoder_channels, num_encoder, encoder_buffer, rc, " via=hil_read");
  if (num_analog > 0)
    log_read_doubles("hil_read_analog", analog_channels, num_analog, analog_buffer, rc, " via=hil_read");
  if (num_other > 0)
    log_read_doubles("hil_read_other", other_channels, num_other, other_buffer, rc, " via=hil_read");
  return rc;
}

AERO2_HIL_EXPORT t_error hil_write_analog(t_card card, const t_uint32 channels[], t_uint32 n,
                                          const t_double buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (!valid(card)) {
    log_line(true, "hil_write_analog rc=%d", static_cast<int>(kErrCard));
    return kErrCard;
  }
  Board& b = *g_board;
  ++b.calls_write_analog;
  count_call(b, kWriteClass);
  const t_error rc = check_outputs(b, channels, n, nullptr, 0, nullptr, 0);
  if (rc == 0) apply_outputs(b, channels, n, buffer, nullptr, 0, nullptr, nullptr, 0, nullptr);
  log_line(false, "hil_write_analog ch=%s v=%s rc=%d", list_int(channels, n).c_str(), list(buffer, n).c_str(),
           static_cast<int>(rc));
  // The end of a control cycle, even when the write was refused: time goes on for the plant.
  if (b.any_read) b.pending_advance = true;
  return rc;
}

AERO2_HIL_EXPORT t_error hil_write_digital(t_card card, const t_uint32 lines[], t_uint32 n,
                                           const t_boolean buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = kErrCard;
  if (valid(card)) {
    Board& b = *g_board;
    count_call(b, kWriteClass);
    rc = check_outputs(b, nullptr, 0, lines, n, nullptr, 0);
    if (rc == 0) apply_outputs(b, nullptr, 0, nullptr, lines, n, buffer, nullptr, 0, nullptr);
  }
  log_line(true, "hil_write_digital ch=%s v=%s rc=%d", list_int(lines, n).c_str(),
           list_int(buffer, n).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_write_other(t_card card, const t_uint32 channels[], t_uint32 n,
                                         const t_double buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = kErrCard;
  if (valid(card)) {
    Board& b = *g_board;
    count_call(b, kWriteClass);
    rc = check_outputs(b, nullptr, 0, nullptr, 0, channels, n);
    if (rc == 0) apply_outputs(b, nullptr, 0, nullptr, nullptr, 0, nullptr, channels, n, buffer);
  }
  log_line(true, "hil_write_other ch=%s v=%s rc=%d", list_int(channels, n).c_str(), list(buffer, n).c_str(),
           static_cast<int>(rc));
  return rc;
}

// All output kinds in one transaction: every channel is checked before any is written (the Aero 2 has no
// PWM outputs).
AERO2_HIL_EXPORT t_error hil_write(t_card card, const t_uint32 analog_channels[], t_uint32 num_analog,
                                   const t_uint32 /*pwm_channels*/[], t_uint32 num_pwm,
                                   const t_uint32 digital_lines[], t_uint32 num_digital,
                                   const t_uint32 other_channels[], t_uint32 num_other,
                                   const t_double analog_buffer[], const t_double /*pwm_buffer*/[],
                                   const t_boolean digital_buffer[], const t_double other_buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (!valid(card)) {
    log_line(true, "hil_write rc=%d", static_cast<int>(kErrCard));
    return kErrCard;
  }
  Board& b = *g_board;
  if (b.opt.no_hil_write) {
    log_line(true, "hil_write rc=%d (not supported)", static_cast<int>(kErrWriteNotSupported));
    return kErrWriteNotSupported;
  }
  count_call(b, kWriteClass);
  if (num_analog > 0) ++b.calls_write_analog;
  t_error rc = num_pwm != 0 ? kErrChannel : 0;
  if (rc == 0)
    rc = check_outputs(b, analog_channels, num_analog, digital_lines, num_digital, other_channels, num_other);
  if (rc == 0) {
    apply_outputs(b, analog_channels, num_analog, analog_buffer, digital_lines, num_digital, digital_buffer,
                  other_channels, num_other, other_buffer);
  }
  // One transaction: logged as the amplifier and LED lines first, then the voltages (the order the safe-start
  // check reads as "enabled, then driven").
  if (num_other > 0) {
    log_line(true, "hil_write_other ch=%s v=%s via=hil_write rc=%d",
             list_int(other_channels, num_other).c_str(), list(other_buffer, num_other).c_str(),
             static_cast<int>(rc));
  }
  if (num_digital > 0) {
    log_line(true, "hil_write_digital ch=%s v=%s via=hil_write rc=%d",
             list_int(digital_lines, num_digital).c_str(), list_int(digital_buffer, num_digital).c_str(),
             static_cast<int>(rc));
  }
  if (num_analog > 0) {
    log_line(false, "hil_write_analog ch=%s v=%s via=hil_write rc=%d",
             list_int(analog_channels, num_analog).c_str(), list(analog_buffer, num_analog).c_str(),
             static_cast<int>(rc));
  }
  if (num_analog > 0 && b.any_read) b.pending_advance = true;  // the end of a control cycle
  return rc;
}

AERO2_HIL_EXPORT t_error hil_set_encoder_counts(t_card card, const t_uint32 channels[], t_uint32 n,
                                                const t_int32 buffer[]) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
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
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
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
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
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
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
  t_error rc = valid(card) ? 0 : kErrCard;
  if (rc == 0 && g_board->opt.no_other_expiration) rc = kErrOtherExpirationNotSupported;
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
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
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
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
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
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
  t_error rc = valid(card) ? 0 : kErrCard;
  if (rc == 0) g_board->wd_running = false;
  log_line(true, "hil_watchdog_stop rc=%d", static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_watchdog_clear(t_card card) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (valid(card)) count_call(*g_board, kOtherClass);
  t_error rc = valid(card) ? 0 : kErrCard;
  // Like the board: clearing a watchdog that has not expired is an error ("nothing to clear"), which callers
  // that clear unconditionally ignore.
  if (rc == 0 && g_board->opt.clear_fails) rc = kErrClearFailed;
  if (rc == 0 && !g_board->wd_expired) rc = kErrNothingToClear;
  if (rc == 0) g_board->wd_expired = false;  // outputs stay in their expiration states until written
  log_line(true, "hil_watchdog_clear rc=%d", static_cast<int>(rc));
  return rc;
}

// ---- The reader task ---------------------------------------------------------------------------------

namespace {

Task* task_handle() {
  return reinterpret_cast<Task*>(&g_board);  // any non-null address: the one task of the one board
}

bool valid_task(t_task task) {
  return g_open && g_board && g_board->task && task == task_handle();
}

}  // namespace

AERO2_HIL_EXPORT t_error hil_task_create_reader(t_card card, t_uint32 samples_in_buffer,
                                                const t_uint32 analog_channels[], t_uint32 num_analog,
                                                const t_uint32 encoder_channels[], t_uint32 num_encoder,
                                                const t_uint32 /*digital_lines*/[], t_uint32 num_digital,
                                                const t_uint32 other_channels[], t_uint32 num_other,
                                                t_task* task) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid(card) && task != nullptr ? 0 : kErrCard;
  if (rc == 0 && (g_board->task || samples_in_buffer == 0 || num_digital != 0 || num_analog > 2 ||
                  num_encoder > 4 || num_other > 4))
    rc = kErrTask;
  for (t_uint32 i = 0; rc == 0 && i < num_analog; ++i) {
    if (analog_channels[i] > 1) rc = kErrChannel;
  }
  for (t_uint32 i = 0; rc == 0 && i < num_encoder; ++i) {
    if (encoder_channels[i] > 3) rc = kErrChannel;
  }
  for (t_uint32 i = 0; rc == 0 && i < num_other; ++i) {
    const t_uint32 c = other_channels[i];
    if (c != aero2_channels::kPitchRate && c != 14000 && c != 14001) rc = kErrChannel;
  }
  if (rc == 0) {
    ReaderTask t;
    t.buffer = samples_in_buffer;
    t.n_analog = num_analog;
    t.n_encoder = num_encoder;
    t.n_other = num_other;
    std::copy(analog_channels, analog_channels + num_analog, t.analog);
    std::copy(encoder_channels, encoder_channels + num_encoder, t.encoder);
    std::copy(other_channels, other_channels + num_other, t.other);
    g_board->task = t;
    *task = task_handle();
  } else if (task != nullptr) {
    *task = nullptr;
  }
  log_line(true, "hil_task_create_reader buffer=%u analog=%s encoder=%s other=%s rc=%d", samples_in_buffer,
           list_int(analog_channels, num_analog).c_str(), list_int(encoder_channels, num_encoder).c_str(),
           list_int(other_channels, num_other).c_str(), static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_task_set_buffer_overflow_mode(t_task task, t_buffer_overflow_mode mode) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid_task(task) ? 0 : kErrTask;
  if (rc == 0 && mode != BUFFER_MODE_ERROR_ON_OVERFLOW && mode != BUFFER_MODE_OVERWRITE_ON_OVERFLOW)
    rc = kErrTask;
  if (rc == 0) g_board->task->mode = mode;
  log_line(true, "hil_task_set_buffer_overflow_mode mode=%u rc=%d", static_cast<unsigned>(mode),
           static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_int hil_task_get_buffer_overflows(t_task task) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  if (!valid_task(task)) return kErrTask;
  return static_cast<t_int>(g_board->task->overflows);  // host-side count: no transaction
}

AERO2_HIL_EXPORT t_error hil_task_start(t_task task, t_clock clock, t_double frequency,
                                        t_uint32 num_samples) {
  transaction_wait();
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid_task(task) ? 0 : kErrTask;
  if (rc == 0 && (clock != HARDWARE_CLOCK_0 || !(frequency > 0.0) || num_samples != kInfiniteSamples ||
                  g_board->task->running))
    rc = kErrTask;  // only what the backend uses is emulated: HARDWARE_CLOCK_0, run until stopped
  if (rc == 0 && unplugged(*g_board)) rc = kErrDisconnected;
  if (rc == 0) {
    Board& b = *g_board;
    count_call(b, kOtherClass);
    ReaderTask& t = *b.task;
    t.running = true;
    t.t0 = wall_now();
    t.period_wall = 1.0 / (frequency * b.opt.board_clock_scale);
    t.next_unread = 0;
    t.overflows = 0;
    // The board samples at `frequency`: the plant moves one sample period per sample from here on.
    b.opt.period_s = 1.0 / frequency;
    if (b.pending_advance || !b.any_read) {
      b.pending_advance = false;
    }
    t.cycle0 = b.cycles;
  }
  log_line(true, "hil_task_start clock=%d frequency=%.3f rc=%d", static_cast<int>(clock), frequency,
           static_cast<int>(rc));
  return rc;
}

// Blocks until the next sample is readable: sample i is taken at t0 + (i+1)·period (board clock) and
// readable a transaction later. One sample per call.
AERO2_HIL_EXPORT t_int hil_task_read(t_task task, t_uint32 num_samples, t_double analog_buffer[],
                                     t_int32 encoder_buffer[], t_boolean /*digital_buffer*/[],
                                     t_double other_buffer[]) {
  std::unique_lock<std::mutex> lock(g_mutex);
  if (!valid_task(task) || !g_board->task->running || num_samples != 1) return kErrTask;
  auto produced = [](const ReaderTask& t, double latency, double now) -> std::uint64_t {
    const double n = std::floor((now - t.t0 - latency) / t.period_wall);
    return n > 0.0 ? static_cast<std::uint64_t>(n) : 0;
  };
  {
    const ReaderTask& t = *g_board->task;
    const double latency = g_board->opt.transaction_s;
    if (produced(t, latency, wall_now()) <= t.next_unread) {
      const double at = t.t0 + static_cast<double>(t.next_unread + 1) * t.period_wall + latency;
      lock.unlock();
      wait_until(at);
      lock.lock();
      if (!valid_task(task) || !g_board->task->running) return kErrTask;
    }
  }
  Board& b = *g_board;
  ReaderTask& t = *b.task;
  // At least the sample waited for: floor() of the arrival time itself may round one sample down.
  const std::uint64_t available =
      std::max(produced(t, b.opt.transaction_s, wall_now()), t.next_unread + 1) - t.next_unread;
  if (available > t.buffer) {
    if (t.mode != BUFFER_MODE_OVERWRITE_ON_OVERFLOW) {
      log_line(true, "hil_task_read rc=%d (buffer overflow)", static_cast<int>(kErrOverflow));
      return kErrOverflow;
    }
    t.overflows += available - t.buffer;
    b.task_overflows += available - t.buffer;
    log_line(true, "event task_overflow overwritten=%llu total=%llu",
             static_cast<unsigned long long>(available - t.buffer),
             static_cast<unsigned long long>(t.overflows));
    t.next_unread += available - t.buffer;
  }
  const std::uint64_t index = t.next_unread++;
  // The plant at the sample's instant: one board period per sample since the start, skipped ones included.
  if (!b.any_read) {
    for (auto& c : b.cycle_calls) c = 0;
  }
  b.any_read = true;
  b.pending_advance = false;
  while (b.cycles < t.cycle0 + index + 1) advance(b);
  count_call(b, kReadClass);
  ++b.calls_read;
  t_error rc = 0;
  if (unplugged(b)) rc = kErrDisconnected;
  if (rc == 0 && b.cycles >= b.opt.read_error_after) rc = kErrReadInjected;
  if (rc == 0 && b.wd_expired && b.opt.expiry_refuses_reads) rc = kErrProtected;
  if (rc == 0) rc = fill_analog(b, t.analog, t.n_analog, analog_buffer);
  if (rc == 0) rc = fill_encoders(b, t.encoder, t.n_encoder, encoder_buffer);
  if (rc == 0) rc = fill_other(b, t.other, t.n_other, other_buffer);
  if (b.opt.log_reads || rc != 0) {
    log_line(rc != 0, "hil_task_read sample=%llu rc=%d", static_cast<unsigned long long>(index),
             static_cast<int>(rc < 0 ? rc : 1));
  }
  return rc < 0 ? rc : 1;
}

AERO2_HIL_EXPORT t_error hil_task_stop(t_task task) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid_task(task) ? 0 : kErrTask;
  if (rc == 0) g_board->task->running = false;
  log_line(true, "hil_task_stop rc=%d", static_cast<int>(rc));
  return rc;
}

AERO2_HIL_EXPORT t_error hil_task_delete(t_task task) {
  const std::lock_guard<std::mutex> lock(g_mutex);
  t_error rc = valid_task(task) ? 0 : kErrTask;
  if (rc == 0) g_board->task.reset();
  log_line(true, "hil_task_delete rc=%d", static_cast<int>(rc));
  return rc;
}

#ifndef AERO2_HIL_EMU_OMIT_MSG
// Quanser's SDK exports this from libquanser_common; the emulated libhil exports it itself unless built
// without it (the variants that test the look-up in the common runtime library and the numeric fallback).
AERO2_HIL_EXPORT t_int msg_get_error_messageA(const char* /*locale*/, t_error code, char* buffer,
                                              std::size_t length) {
  if (buffer == nullptr || length == 0) return -1;
  if (code == kErrConfig) {
    const std::lock_guard<std::mutex> lock(g_mutex);
    std::snprintf(buffer, length, "emulated libhil: AERO2_HIL_EMU_CONFIG could not be read: %s",
                  g_config_error.c_str());
    return 0;
  }
  return aero2::hil_emu::error_text(code, "emulated libhil", buffer, length);
}
#endif
