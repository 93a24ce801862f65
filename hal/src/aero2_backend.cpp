#include "aero2/hal/aero2_backend.hpp"

#include <dirent.h>
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <mutex>
#include <numbers>
#include <sstream>

namespace aero2::hal {

namespace {

namespace ch = hil::aero2_channels;

// The Aero 2 manual's absolute maximum per motor; the loop's clamp (loop.voltage_limit) is normally lower.
constexpr double kMaxMotorVoltage = 24.0;

constexpr hil::t_uint32 kMotorVoltageChannels[2] = {ch::kMotorVoltage0, ch::kMotorVoltage1};
constexpr hil::t_uint32 kAmpEnableLines[2] = {ch::kAmpEnable0, ch::kAmpEnable1};
constexpr hil::t_uint32 kCurrentChannels[2] = {ch::kMotorCurrent0, ch::kMotorCurrent1};
constexpr hil::t_uint32 kAllEncoders[4] = {ch::kMotorEncoder0, ch::kMotorEncoder1, ch::kPitchEncoder,
                                           ch::kYawEncoder};
constexpr hil::t_uint32 kPitchEncoder[1] = {ch::kPitchEncoder};
constexpr hil::t_uint32 kPitchRate[1] = {ch::kPitchRate};
constexpr hil::t_uint32 kLedChannels[3] = {ch::kLedRed, ch::kLedGreen, ch::kLedBlue};
constexpr hil::t_uint32 kAccelChannels[3] = {ch::kAccelX, ch::kAccelY, ch::kAccelZ};
constexpr double kGravity = 9.80665;  // m/s²
constexpr hil::t_boolean kAmplifiersOn[2] = {1, 1};
constexpr hil::t_boolean kAmplifier0Only[2] = {1, 0};

// The watchdog is reloaded every timeout/4 of loop time rather than every tick: a reload is a transaction of
// its own, and a tick is meant to cost one read and one write. A stall of more than 3/4 of the timeout still
// expires it.
constexpr double kReloadFraction = 0.25;

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// The process-wide safety net: every configured board, so exit() and std::terminate still reach the safe
// state.
constexpr std::size_t kMaxBoards = 8;
std::array<std::atomic<Aero2Backend*>, kMaxBoards> g_live_boards{};
std::terminate_handler g_previous_terminate = nullptr;

void register_board(Aero2Backend* b) noexcept {
  for (auto& slot : g_live_boards) {
    Aero2Backend* expected = nullptr;
    if (slot.compare_exchange_strong(expected, b)) return;
  }
}

void unregister_board(Aero2Backend* b) noexcept {
  for (auto& slot : g_live_boards) {
    Aero2Backend* expected = b;
    if (slot.compare_exchange_strong(expected, nullptr)) return;
  }
}

void on_terminate() {
  Aero2Backend::emergency_stop_all();
  if (g_previous_terminate != nullptr) g_previous_terminate();
  std::abort();
}

// HIL locks an open board with a POSIX named semaphore (/dev/shm/sem.<name>, the name containing the board
// type); a process that dies without hil_close (SIGKILL, a crash) leaves it taken, and every later hil_open
// fails. Returns the semaphores whose name contains board_type, each with a live process that has it mapped
// (pid and command name) or "" when none has: stale. A mapping is matched by the file's inode (glibc maps a
// new semaphore under a temporary name before it links it to its own).
std::vector<std::pair<std::string, std::string>> board_locks(const std::string& board_type) {
  std::vector<std::pair<std::string, std::string>> locks;
  std::vector<unsigned long> inodes;
  if (DIR* shm = ::opendir("/dev/shm")) {
    while (const dirent* e = ::readdir(shm)) {
      const std::string name = e->d_name;
      struct stat st {};
      const std::string path = "/dev/shm/" + name;
      if (name.rfind("sem.", 0) == 0 && name.find(board_type) != std::string::npos &&
          ::stat(path.c_str(), &st) == 0) {
        locks.emplace_back(path, "");
        inodes.push_back(static_cast<unsigned long>(st.st_ino));
      }
    }
    ::closedir(shm);
  }
  if (locks.empty()) return locks;
  // A named semaphore in use is mapped: find the processes whose maps hold its inode in /dev/shm.
  if (DIR* proc = ::opendir("/proc")) {
    while (const dirent* e = ::readdir(proc)) {
      const std::string pid = e->d_name;
      if (pid.empty() || pid.find_first_not_of("0123456789") != std::string::npos) continue;
      std::ifstream maps("/proc/" + pid + "/maps");
      std::string line;
      while (std::getline(maps, line)) {
        if (line.find("/dev/shm/") == std::string::npos) continue;
        // address perms offset dev inode path
        std::istringstream fields(line);
        std::string address, perms, offset, dev;
        unsigned long inode = 0;
        if (!(fields >> address >> perms >> offset >> dev >> inode)) continue;
        for (std::size_t i = 0; i < locks.size(); ++i) {
          if (locks[i].second.empty() && inodes[i] == inode) {
            std::ifstream comm("/proc/" + pid + "/comm");
            std::string name;
            std::getline(comm, name);
            locks[i].second = "pid " + pid + " (" + name + ")";
          }
        }
      }
    }
    ::closedir(proc);
  }
  return locks;
}

void install_safety_net() {
  static std::once_flag once;
  std::call_once(once, [] {
    std::atexit([] { Aero2Backend::emergency_stop_all(); });
    g_previous_terminate = std::set_terminate(on_terminate);
  });
}

}  // namespace

void Aero2Backend::emergency_stop_all() noexcept {
  for (auto& slot : g_live_boards) {
    Aero2Backend* b = slot.exchange(nullptr);
    if (b != nullptr) b->cleanup();
  }
}

Aero2Backend::Aero2Backend(const Aero2Params& params) : params_(params) {}

Aero2Backend::~Aero2Backend() {
  cleanup();
}

hil::t_error Aero2Backend::write_leds(const LedColour& colour) noexcept {
  return lib_->fn().write_other(card_, kLedChannels, 3, colour.data());
}

hil::t_error Aero2Backend::write_voltages(double u0, double u1) noexcept {
  const double v[2] = {u0, u1};
  return lib_->fn().write_analog(card_, kMotorVoltageChannels, 2, v);
}

hil::t_error Aero2Backend::write_tick_voltages(const double (&v)[2]) noexcept {
  if (!separate_writes_) {
    const hil::t_error rc = lib_->fn().write(card_, kMotorVoltageChannels, 2, nullptr, 0, nullptr, 0, nullptr,
                                             0, v, nullptr, nullptr, nullptr);
    if (rc != hil::errors::kWriteNotSupported) return rc;
    separate_writes_ = true;  // from now on the analog write alone (the same one channel kind)
  }
  return write_voltages(v[0], v[1]);
}

hil::t_error Aero2Backend::write_amplifiers(bool enable0, bool enable1) noexcept {
  const hil::t_boolean lines[2] = {static_cast<hil::t_boolean>(enable0 ? 1 : 0),
                                   static_cast<hil::t_boolean>(enable1 ? 1 : 0)};
  return lib_->fn().write_digital(card_, kAmpEnableLines, 2, lines);
}

void Aero2Backend::safe_stop() noexcept {
  if (state_ != State::configured && state_ != State::active) return;
  const auto& f = lib_->fn();
  // 0 V first, then amplifiers off (Quanser's order), then the LED.
  bool failed = write_voltages(0.0, 0.0) < 0;
  failed = (write_amplifiers(false, false) < 0) || failed;
  failed = (write_leds(params_.led_fault) < 0) || failed;
  stop_task();
  (void)f.watchdog_stop(card_);
  (void)f.watchdog_clear(card_);
  watchdog_running_ = false;
  amplifiers_on_ = false;
  if (failed || watchdog_expired_) {
    // An expired watchdog protects the outputs until cleared, so the writes above may have been refused;
    // now that it is cleared, write the safe outputs again so they are ours and not only the expiration
    // state.
    (void)write_voltages(0.0, 0.0);
    (void)write_amplifiers(false, false);
    (void)write_leds(params_.led_fault);
  }
  state_ = State::safe;
}

void Aero2Backend::stop_task() noexcept {
  if (task_ != nullptr && task_started_) (void)lib_->fn().task_stop(task_);
  task_started_ = false;
  sample_ready_ = false;
}

void Aero2Backend::delete_task() noexcept {
  if (task_ == nullptr) return;
  stop_task();
  (void)lib_->fn().task_delete(task_);
  task_ = nullptr;
}

void Aero2Backend::close_board() noexcept {
  if (card_ != nullptr) {
    safe_stop();
    delete_task();
    (void)lib_->fn().close(card_);
    card_ = nullptr;
  }
  unregister_board(this);
  usb_.reset();
  state_ = State::closed;
}

IoStatus Aero2Backend::trip(FaultCode code, const char* format, ...) noexcept {
  if (!fault_.active()) {
    char text[sizeof fault_.text];
    va_list args;
    va_start(args, format);
    std::vsnprintf(text, sizeof text, format, args);
    va_end(args);
    fault_.set(code, "%s", text);
  }
  safe_stop();
  return IoStatus::fault;
}

IoStatus Aero2Backend::trip_hil(const char* call, hil::t_error rc) noexcept {
  char message[128];
  lib_->error_text(rc, message, sizeof message);
  return trip(FaultCode::device_error, "aero2: %s failed: %s (HIL error %d)", call, message,
              static_cast<int>(rc));
}

IoStatus Aero2Backend::trip_refused(const char* call, hil::t_error rc) noexcept {
  // An expired watchdog protects the outputs, so a refused write is usually the first sign of it between two
  // reloads; hil.h says an expired watchdog "prevents further access to the hardware", so a board may refuse
  // reads too. Ask the watchdog, so that the cause is named as such.
  if (watchdog_running_ && !watchdog_expired_ && lib_->fn().watchdog_reload(card_) == 0) {
    watchdog_expired_ = true;
    return trip(
        FaultCode::watchdog_expired,
        "aero2: the hardware watchdog had expired (timeout %.0f ms): a tick came too late or the board "
        "stopped; the outputs went to 0 V, amplifiers off (%s refused)",
        params_.watchdog_timeout_s * 1e3, call);
  }
  return trip_hil(call, rc);
}

void Aero2Backend::fail_setup(const char* call, hil::t_error rc, const char* hint) {
  char message[160];
  lib_->error_text(rc, message, sizeof message);
  char text[512];
  std::snprintf(text, sizeof text, "aero2: %s failed: %s (HIL error %d)%s", call, message,
                static_cast<int>(rc), hint);
  close_board();
  throw Error(text);
}

bool Aero2Backend::read_level(double& pitch_rad, double& magnitude, hil::t_error& rc, int samples) noexcept {
  double sum[3] = {0.0, 0.0, 0.0};
  const int n = std::max(1, samples);
  for (int i = 0; i < n; ++i) {
    double a[3] = {0.0, 0.0, 0.0};
    rc = lib_->fn().read_other(card_, kAccelChannels, 3, a);
    if (rc < 0) return false;
    for (int k = 0; k < 3; ++k) sum[k] += a[k] / n;
  }
  const double along = params_.level_along.sign * sum[params_.level_along.index];
  const double vertical = params_.level_vertical.sign * sum[params_.level_vertical.index];
  pitch_rad = std::atan2(along, vertical);
  magnitude = std::sqrt(sum[0] * sum[0] + sum[1] * sum[1] + sum[2] * sum[2]);
  level_along_ = along;
  level_vertical_ = vertical;
  return true;
}

void Aero2Backend::check_level() {
  if (!(params_.level_max_rad > 0.0)) return;
  double pitch = 0.0;
  double magnitude = 0.0;
  hil::t_error rc = 0;
  if (!read_level(pitch, magnitude, rc, params_.level_samples)) {
    fail_setup("hil_read_other (accelerometer, other 4000..4002)", rc,
               ": the level check before zeroing the pitch needs the Aero 2's accelerometer "
               "(aero2.level.max_deg: 0 skips the check)");
  }
  auto axis = [](const AccelAxis& a) {
    return std::string(a.sign > 0 ? "+" : "-") + static_cast<char>('x' + a.index);
  };
  char text[1024];
  if (magnitude < 0.8 * kGravity || magnitude > 1.2 * kGravity) {
    std::snprintf(text, sizeof text,
                  "aero2: the accelerometer (other 4000..4002) reads %.2f m/s^2, not gravity's %.2f: the "
                  "beam is moving, or these channels are not the accelerometer. Let the beam hang still, "
                  "then configure again (aero2.level.max_deg: 0 skips the level check)",
                  magnitude, kGravity);
    close_board();
    throw Error(text);
  }
  if (std::abs(pitch) > params_.level_max_rad) {
    std::snprintf(
        text, sizeof text,
        "aero2: the beam rests %+.1f deg off level (accelerometer: %s %.2f m/s^2 along the beam, %s %.2f "
        "m/s^2 across it), more than aero2.level.max_deg %.1f deg: zeroed here, 0 deg would be %+.1f deg off "
        "level and every limit (trip, envelope, reference) with it. The encoder was not zeroed. Let the beam "
        "hang still at its level rest (balance it if it rests tilted), then start again (`aero2ctl reset` "
        "after a fault)",
        pitch * kRadToDeg, axis(params_.level_along).c_str(), level_along_,
        axis(params_.level_vertical).c_str(), level_vertical_, params_.level_max_rad * kRadToDeg,
        pitch * kRadToDeg);
    close_board();
    throw Error(text);
  }
  level_rad_ = pitch;  // the daemon logs it (hal/ does not log)
}

void Aero2Backend::configure() {
  cleanup();
  fault_.clear();
  device_lost_.store(false, std::memory_order_release);
  watchdog_expired_ = false;
  watchdog_running_ = false;
  amplifiers_on_ = false;
  last_reload_s_ = 0.0;
  sample_ready_ = false;
  sample_failed_call_ = nullptr;
  sample_failed_rc_ = 0;
  overflows_ = 0;
  have_last_ = false;
  last_time_s_ = 0.0;
  last_counts_ = 0;
  last_rate_counts_s_ = 0.0;
  rate_residual_counts_ = 0.0;
  current_sq_filtered_ = {0.0, 0.0};
  current_abs_filtered_ = {0.0, 0.0};
  separate_writes_ = false;
  setup_warning_[0] = '\0';
  level_rad_ = kNotAvailable;
  std::snprintf(usb_text_, sizeof usb_text_, "%04x:%04x", params_.usb.vendor, params_.usb.product);

  // libhil first: without Quanser's SDK nothing else can work, and that is the message to give.
  if (!lib_) lib_ = std::make_unique<HilLibrary>(params_.library);
  if (params_.usb_check) usb_ = std::make_unique<UsbDeviceMonitor>(params_.usb, &device_lost_);

  const auto& f = lib_->fn();
  hil::t_card card = nullptr;
  const hil::t_error rc = f.open(params_.board_type.c_str(), params_.identifier.c_str(), &card);
  if (rc < 0 || card == nullptr) {
    usb_.reset();
    char message[160];
    lib_->error_text(rc, message, sizeof message);
    std::string why = "aero2: hil_open(\"" + params_.board_type + "\", \"" + params_.identifier +
                      "\") failed: " + message + " (HIL error " + std::to_string(rc) + ").";
    std::string stale;
    std::string held;
    for (const auto& [path, holder] : board_locks(params_.board_type)) {
      if (holder.empty()) {
        stale += (stale.empty() ? "" : ", ") + path;
      } else {
        held += (held.empty() ? "" : ", ") + path + " held by " + holder;
      }
    }
    if (!stale.empty()) {
      why += " The board lock " + stale +
             " was left by a process that died with the board open (SIGKILL, a crash) and no live process "
             "holds it: remove it with `sudo rm " +
             stale +
             "` (replugging the Aero 2 does not clear it; the unit's RemoveIPC=yes is meant to remove the "
             "service user's IPC objects when it stops: docs/bench.md §13), then start again.";
    } else if (!held.empty()) {
      why += " The board is open in another process: " + held + ". Stop it first.";
    } else {
      why += " Is the Aero 2 connected and switched on, and not held open by another process?";
    }
    throw Error(why);
  }
  card_ = card;
  state_ = State::configured;
  install_safety_net();
  register_board(this);

  // A run that was killed (SIGKILL, power cut of the PC) leaves the watchdog expired and the outputs
  // protected: clear it before the first write, as QUARC does. Only its "nothing to clear" error is expected
  // (QUARC ignores that one alone): any other leaves the outputs protected, and the writes below would fail.
  hil::t_error e = f.watchdog_clear(card_);
  if (e < 0 && e != hil::errors::kWatchdogClear)
    fail_setup("hil_watchdog_clear", e,
               ": the watchdog an earlier run left expired could not be cleared, so the outputs stay "
               "protected; switch the Aero 2 off and on");

  e = write_voltages(0.0, 0.0);
  if (e < 0) fail_setup("hil_write_analog (0 V)", e, "");
  e = write_amplifiers(false, false);
  if (e < 0) fail_setup("hil_write_digital (amplifiers off)", e, "");
  // The zero below is where the beam rests now: only when the accelerometer says that is level.
  check_level();
  const hil::t_int32 zeros[4] = {0, 0, 0, 0};
  e = f.set_encoder_counts(card_, kAllEncoders, 4, zeros);
  if (e < 0)
    fail_setup("hil_set_encoder_counts", e, ": the beam must rest at its start position when configuring");
  e = write_leds(params_.led_armed);
  if (e < 0) fail_setup("hil_write_other (LED)", e, "");
  const double zero_volts[2] = {0.0, 0.0};
  e = f.watchdog_set_analog_expiration_state(card_, kMotorVoltageChannels, 2, zero_volts);
  if (e < 0) fail_setup("hil_watchdog_set_analog_expiration_state", e, "");
  const hil::t_digital_state low[2] = {hil::DIGITAL_STATE_LOW, hil::DIGITAL_STATE_LOW};
  e = f.watchdog_set_digital_expiration_state(card_, kAmpEnableLines, 2, low);
  if (e < 0) fail_setup("hil_watchdog_set_digital_expiration_state", e, "");
  e = f.watchdog_set_other_expiration_state(card_, kLedChannels, 3, params_.led_fault.data());
  if (e < 0) {
    // The LED is no safety output: hil.h says most cards have no expiration states for other outputs. The
    // motors' 0 V and the amplifiers' off above are what the watchdog must apply, and those stay fatal.
    char message[160];
    lib_->error_text(e, message, sizeof message);
    std::snprintf(setup_warning_, sizeof setup_warning_,
                  "aero2: the board refused the LED's watchdog expiration state (hil_watchdog_set_other_"
                  "expiration_state: %s, HIL error %d): an expired watchdog still drops the motors to 0 V "
                  "with the amplifiers off, but the LED keeps its last colour",
                  message, static_cast<int>(e));
  }
  // The watchdog itself starts at the first read(), the loop's first tick: what lies between here and there
  // (activate, mlockall, starting the loop thread, a disarmed start) cannot trip it.
}

void Aero2Backend::activate() {
  if (state_ != State::configured) {
    throw Error(state_ == State::active
                    ? "aero2: activate() twice"
                    : "aero2: activate() needs a configured board: call configure() first");
  }
  if (watchdog_expired_) {
    throw Error("aero2: activate() after the hardware watchdog expired: configure() again");
  }
  if (watchdog_running_) {
    // A disarmed loop ran on the configured board (aero2d on a physical backend) and started the watchdog;
    // its thread has stopped, and the next one starts only after this call. Stop and clear the watchdog
    // (the outputs are at 0 V with the amplifiers off already): the new loop's first read() starts it
    // again, so the gap between the two threads cannot expire it.
    const auto& f = lib_->fn();
    (void)f.watchdog_stop(card_);
    (void)f.watchdog_clear(card_);
    watchdog_running_ = false;
  }
  // 0 V now; the amplifiers are enabled by the first write(), after the first read() has started the
  // watchdog, so they are never on without a running watchdog.
  const hil::t_error e = write_voltages(0.0, 0.0);
  if (e < 0) fail_setup("hil_write_analog (0 V)", e, "");
  state_ = State::active;
}

void Aero2Backend::prepare_sample_clock(double period_s) {
  if (card_ == nullptr || !(state_ == State::configured || state_ == State::active)) {
    throw Error("aero2: the hardware clock needs a configured board: call configure() first");
  }
  if (!(period_s > 0.0)) throw Error("aero2: the hardware clock needs a base period > 0");
  delete_task();
  const auto& f = lib_->fn();
  hil::t_task task = nullptr;
  // The per-tick inputs, in the reader's order: analog (currents), encoder (pitch), other (rate).
  hil::t_error e =
      f.task_create_reader(card_, static_cast<hil::t_uint32>(params_.clock_buffer_samples), kCurrentChannels,
                           2, kPitchEncoder, 1, nullptr, 0, kPitchRate, 1, &task);
  if (e < 0 || task == nullptr) fail_setup("hil_task_create_reader", e, "");
  task_ = task;
  e = f.task_set_buffer_overflow_mode(task_, hil::BUFFER_MODE_OVERWRITE_ON_OVERFLOW);
  if (e < 0) fail_setup("hil_task_set_buffer_overflow_mode (overwrite)", e, "");
  task_frequency_hz_ = 1.0 / period_s;
  task_started_ = false;
  sample_ready_ = false;
  sample_failed_call_ = nullptr;
  overflows_ = 0;
}

std::uint64_t Aero2Backend::wait_sample() noexcept {
  sample_ready_ = false;
  if (sample_failed_call_ != nullptr) return 0;  // already failed: the next read() trips
  if (task_ == nullptr) {
    sample_failed_call_ = "wait_sample (no reader task: prepare_sample_clock was not called)";
    sample_failed_rc_ = 0;
    return 0;
  }
  const auto& f = lib_->fn();
  if (!task_started_) {
    const hil::t_error e =
        f.task_start(task_, hil::HARDWARE_CLOCK_0, task_frequency_hz_, hil::kInfiniteSamples);
    if (e < 0) {
      sample_failed_call_ = "hil_task_start";
      sample_failed_rc_ = e;
      return 0;
    }
    task_started_ = true;
  }
  // Blocks until the board's next sample is in the buffer.
  const hil::t_int n = f.task_read(task_, 1, sample_analog_, &sample_counts_, nullptr, &sample_rate_);
  if (n < 0) {
    sample_failed_call_ = "hil_task_read";
    sample_failed_rc_ = n;
    return 0;
  }
  if (n != 1) {
    sample_failed_call_ = "hil_task_read (no sample)";
    sample_failed_rc_ = n;
    return 0;
  }
  sample_ready_ = true;
  const hil::t_int overflows = f.task_get_buffer_overflows(task_);
  if (overflows < 0) {
    sample_failed_call_ = "hil_task_get_buffer_overflows";
    sample_failed_rc_ = overflows;
    return 0;
  }
  const hil::t_int skipped = overflows > overflows_ ? overflows - overflows_ : 0;
  overflows_ = overflows;
  return static_cast<std::uint64_t>(skipped);
}

hil::t_error Aero2Backend::read_inputs(hil::t_int32& counts, double (&currents)[2],
                                       double& rate_counts_s) noexcept {
  if (sample_ready_) {
    // The board's reader task sampled these on its clock; wait_sample() fetched them.
    sample_ready_ = false;
    counts = sample_counts_;
    currents[0] = sample_analog_[0];
    currents[1] = sample_analog_[1];
    rate_counts_s = sample_rate_;
    return 0;
  }
  // Immediate mode: every input of the tick in one transaction.
  return lib_->fn().read(card_, kCurrentChannels, 2, kPitchEncoder, 1, nullptr, 0, kPitchRate, 1, currents,
                         &counts, nullptr, &rate_counts_s);
}

IoStatus Aero2Backend::read(double now_s, Measurement& out) noexcept {
  out.time_s = now_s;
  out.truth_pitch_rad = kNotAvailable;
  if (card_ == nullptr) {
    if (!fault_.active()) fault_.set(FaultCode::device_error, "aero2: read() while the board is closed");
    return IoStatus::fault;
  }
  const bool live = state_ == State::configured || state_ == State::active;
  if (live && device_lost_.load(std::memory_order_acquire)) {
    return trip(FaultCode::device_lost, "aero2: the Aero 2 (USB %s) was unplugged", usb_text_);
  }
  const auto& f = lib_->fn();
  if (live && sample_failed_call_ != nullptr) {
    if (sample_failed_rc_ < 0) return trip_refused(sample_failed_call_, sample_failed_rc_);
    return trip(FaultCode::device_error, "aero2: %s failed (returned %d)", sample_failed_call_,
                static_cast<int>(sample_failed_rc_));
  }
  if (live && !watchdog_running_ && !watchdog_expired_) {
    // The loop's first tick: the watchdog starts now, not at configure().
    const hil::t_error rc = f.watchdog_start(card_, params_.watchdog_timeout_s);
    if (rc < 0) return trip_hil("hil_watchdog_start", rc);
    watchdog_running_ = true;
    last_reload_s_ = now_s;
  }
  hil::t_int32 counts = 0;
  double currents[2] = {kNotAvailable, kNotAvailable};
  double rate_counts_s = 0.0;
  hil::t_error rc = read_inputs(counts, currents, rate_counts_s);
  if (rc < 0) return live ? trip_refused("hil_read", rc) : IoStatus::fault;

  const double counts_to_rad = 2.0 * std::numbers::pi / params_.pitch_counts_per_rev;
  out.pitch_counts = counts;
  out.pitch_rad = counts_to_rad * counts;
  out.pitch_rate_rad_s = counts_to_rad * rate_counts_s;
  out.motor_current_a = {currents[0], currents[1]};
  if (!live) return IoStatus::ok;  // safe state: sensors for telemetry only

  if (now_s - last_reload_s_ >= kReloadFraction * params_.watchdog_timeout_s - 1e-9) {
    rc = f.watchdog_reload(card_);
    if (rc < 0) return trip_hil("hil_watchdog_reload", rc);
    if (rc == 0) {
      watchdog_expired_ = true;
      return trip(
          FaultCode::watchdog_expired,
          "aero2: the hardware watchdog had expired (timeout %.0f ms): a tick came too late or the board "
          "stopped; the outputs went to 0 V, amplifiers off",
          params_.watchdog_timeout_s * 1e3);
    }
    last_reload_s_ = now_s;
  }

  if (std::abs(out.pitch_rad) > params_.pitch_limit_rad) {
    return trip(FaultCode::pitch_limit, "aero2: pitch %.1f deg beyond aero2.pitch_limit_deg %.1f deg",
                out.pitch_rad * kRadToDeg, params_.pitch_limit_rad * kRadToDeg);
  }
  for (int m = 0; m < 2; ++m) {
    if (!std::isfinite(currents[m])) {
      return trip(FaultCode::over_current, "aero2: motor %d current reads %f: no valid current", m,
                  currents[m]);
    }
  }
  const double dt = have_last_ ? now_s - last_time_s_ : 0.0;
  if (dt > 0.0) {
    // Peak limit on |i| low-passed over current.peak_time_constant_ms (docs/bench.md §5): one sample above
    // the limit is not an over-current the amplifier sees, a sustained one is cut within τ·ln(I/(I−I_peak)).
    const double tau = params_.current_peak_time_constant_s;
    const double ap = tau > 0.0 ? 1.0 - std::exp(-dt / tau) : 1.0;
    for (int m = 0; m < 2; ++m) {
      current_abs_filtered_[m] += ap * (std::abs(currents[m]) - current_abs_filtered_[m]);
      if (current_abs_filtered_[m] > params_.current_peak_a) {
        return trip(FaultCode::over_current,
                    "aero2: motor %d current %.2f A (%.2f A low-passed over %.0f ms) beyond the peak limit "
                    "%.2f A",
                    m, currents[m], current_abs_filtered_[m], tau * 1e3, params_.current_peak_a);
      }
    }
    // Thermal (RMS) limit: first-order low-pass of i² with the configured time constant.
    const double a = 1.0 - std::exp(-dt / params_.current_time_constant_s);
    for (int m = 0; m < 2; ++m) {
      current_sq_filtered_[m] += a * (currents[m] * currents[m] - current_sq_filtered_[m]);
      const double rms = std::sqrt(current_sq_filtered_[m]);
      if (rms > params_.current_continuous_a) {
        return trip(
            FaultCode::over_current,
            "aero2: motor %d RMS current %.2f A (time constant %.1f s) beyond the continuous limit %.2f A", m,
            rms, params_.current_time_constant_s, params_.current_continuous_a);
      }
    }
    if (params_.rate_check_tolerance_rad > 0.0) {
      // The rate channel integrated over the tick should match the encoder's change; a leaky sum of the
      // difference stays within a count or two unless the encoder sticks or slips.
      // A rate channel lagging the encoder by L makes the sum −L·Δω (docs/bench.md §5): the configured lag
      // is added back (L·Δrate, through the same leak); an unknown lag of up to one tick more widens the
      // tolerance by dt·|rate|.
      const double leak = std::exp(-dt / params_.rate_check_time_constant_s);
      rate_residual_counts_ = leak * rate_residual_counts_ +
                              0.5 * (rate_counts_s + last_rate_counts_s_) * dt -
                              static_cast<double>(counts - last_counts_) +
                              params_.rate_check_lag_s * (rate_counts_s - last_rate_counts_s_);
      const double residual_rad = std::abs(rate_residual_counts_) * counts_to_rad;
      const double tolerance_rad =
          params_.rate_check_tolerance_rad + dt * std::abs(rate_counts_s) * counts_to_rad;
      if (residual_rad > tolerance_rad) {
        return trip(
            FaultCode::device_error,
            "aero2: the pitch encoder and the rate channel (other 14002) disagree by %.1f deg (tolerance "
            "%.1f deg at %.0f deg/s): stuck or slipping encoder, or a rate channel lagging more than "
            "aero2.rate_check.lag_ms?",
            residual_rad * kRadToDeg, tolerance_rad * kRadToDeg, rate_counts_s * counts_to_rad * kRadToDeg);
      }
    }
  }
  have_last_ = true;
  last_time_s_ = now_s;
  last_counts_ = counts;
  last_rate_counts_s_ = rate_counts_s;
  return IoStatus::ok;
}

IoStatus Aero2Backend::write(const Command& command) noexcept {
  // The library's functions only where it is loaded (active, configured): in the safe and closed states lib_
  // may be null, and even naming lib_->fn() there would be a member call on a null pointer (UBSan, `make
  // sanitize`).
  switch (state_) {
    case State::active: {
      const auto& f = lib_->fn();
      if (!std::isfinite(command.voltage)) {
        return trip(FaultCode::invalid_command, "aero2: non-finite voltage command");
      }
      const double u = std::clamp(command.voltage, -kMaxMotorVoltage, kMaxMotorVoltage);
      const double v[2] = {u, params_.motor_mode == MotorMode::opposed ? -u : 0.0};
      if (amplifiers_on_) {
        const hil::t_error rc = write_tick_voltages(v);
        if (rc < 0) return trip_refused(separate_writes_ ? "hil_write_analog" : "hil_write", rc);
        return IoStatus::ok;
      }
      if (!watchdog_running_) {
        // No read() has started the watchdog yet: the amplifiers stay off and the motors at 0 V.
        if (u != 0.0)
          return trip(FaultCode::invalid_command, "aero2: %.2f V commanded before the first read()", u);
        const hil::t_error rc = write_voltages(0.0, 0.0);
        if (rc < 0) return trip_hil("hil_write_analog", rc);
        return IoStatus::ok;
      }
      // The first write after activate(): voltages, amplifiers on and the LED in the one transaction (0 V was
      // written at configure and activate, so the amplifiers never switch on into an old voltage).
      const hil::t_boolean* enable =
          params_.motor_mode == MotorMode::opposed ? kAmplifiersOn : kAmplifier0Only;
      hil::t_error rc = hil::errors::kWriteNotSupported;
      if (!separate_writes_) {
        rc = f.write(card_, kMotorVoltageChannels, 2, nullptr, 0, kAmpEnableLines, 2, kLedChannels, 3, v,
                     nullptr, enable, params_.led_running.data());
      }
      if (rc == hil::errors::kWriteNotSupported) {
        // No combined hil_write on this board: Quanser's order in three calls, the amplifiers on into the
        // 0 V written at activate(), then the voltages, then the LED.
        separate_writes_ = true;
        rc = f.write_digital(card_, kAmpEnableLines, 2, enable);
        if (rc < 0) return trip_refused("hil_write_digital (amplifiers on)", rc);
        rc = write_voltages(v[0], v[1]);
        if (rc < 0) return trip_refused("hil_write_analog", rc);
        rc = write_leds(params_.led_running);
      }
      if (rc < 0) return trip_refused("hil_write (amplifiers on)", rc);
      amplifiers_on_ = true;
      return IoStatus::ok;
    }
    case State::configured: {
      if (command.voltage != 0.0) {
        return trip(FaultCode::invalid_command, "aero2: %.2f V commanded before activate()", command.voltage);
      }
      const double zero[2] = {0.0, 0.0};
      const hil::t_error rc = write_tick_voltages(zero);
      if (rc < 0) return trip_hil(separate_writes_ ? "hil_write_analog" : "hil_write", rc);
      return IoStatus::ok;
    }
    case State::safe:
      // Outputs are already 0 V with amplifiers off; nothing is written after the safe stop.
      if (command.voltage == 0.0) return IoStatus::ok;
      if (!fault_.active())
        fault_.set(FaultCode::invalid_command, "aero2: voltage commanded after deactivate()");
      return IoStatus::fault;
    case State::closed:
      break;
  }
  if (!fault_.active()) fault_.set(FaultCode::device_error, "aero2: write() while the board is closed");
  return IoStatus::fault;
}

void Aero2Backend::deactivate() noexcept {
  safe_stop();
}

void Aero2Backend::cleanup() noexcept {
  close_board();
}

// Commissioning access: the same HIL calls as read()/write(), without the trips (commissioning checks the
// numbers itself and keeps its own limits) and, for read, without the watchdog reload.
IoStatus Aero2Backend::commission_read(double now_s, Measurement& out) noexcept {
  out.time_s = now_s;
  out.truth_pitch_rad = kNotAvailable;
  if (card_ == nullptr) return IoStatus::fault;
  const auto& f = lib_->fn();
  hil::t_int32 counts = 0;
  double currents[2] = {kNotAvailable, kNotAvailable};
  double rate_counts_s = 0.0;
  if (f.read_encoder(card_, kPitchEncoder, 1, &counts) < 0) return IoStatus::fault;
  if (f.read_analog(card_, kCurrentChannels, 2, currents) < 0) return IoStatus::fault;
  if (f.read_other(card_, kPitchRate, 1, &rate_counts_s) < 0) return IoStatus::fault;
  const double counts_to_rad = 2.0 * std::numbers::pi / params_.pitch_counts_per_rev;
  out.pitch_counts = counts;
  out.pitch_rad = counts_to_rad * counts;
  out.pitch_rate_rad_s = counts_to_rad * rate_counts_s;
  out.motor_current_a = {currents[0], currents[1]};
  return IoStatus::ok;
}

IoStatus Aero2Backend::commission_write_motors(double u0, double u1) noexcept {
  if (state_ != State::active || !std::isfinite(u0) || !std::isfinite(u1)) return IoStatus::fault;
  if (write_voltages(std::clamp(u0, -kMaxMotorVoltage, kMaxMotorVoltage),
                     std::clamp(u1, -kMaxMotorVoltage, kMaxMotorVoltage)) < 0)
    return IoStatus::fault;
  if (!amplifiers_on_) {
    // As the loop's first write(): the amplifiers come on only once the watchdog runs, after the voltages.
    if (!watchdog_running_) return u0 == 0.0 && u1 == 0.0 ? IoStatus::ok : IoStatus::fault;
    if (write_amplifiers(true, true) < 0) return IoStatus::fault;
    amplifiers_on_ = true;
  }
  return IoStatus::ok;
}

int Aero2Backend::commission_reload_watchdog() noexcept {
  if (card_ == nullptr) return -1;
  const auto& f = lib_->fn();
  if (!watchdog_running_ && !watchdog_expired_) {
    // Commissioning drives the board without the loop: its first reload starts the watchdog, as the loop's
    // first read() does.
    const hil::t_error rc = f.watchdog_start(card_, params_.watchdog_timeout_s);
    if (rc < 0) return static_cast<int>(rc);
    watchdog_running_ = true;
    return 1;
  }
  return static_cast<int>(f.watchdog_reload(card_));
}

bool Aero2Backend::commission_read_level(double& pitch_deg, double& magnitude) noexcept {
  if (card_ == nullptr) return false;
  double pitch = 0.0;
  hil::t_error rc = 0;
  if (!read_level(pitch, magnitude, rc, 1)) return false;
  pitch_deg = pitch * kRadToDeg;
  return true;
}

double Aero2Backend::commission_level_max_deg() const noexcept {
  return params_.level_max_rad * kRadToDeg;
}

IoStatus Aero2Backend::commission_write_led(const std::array<double, 3>& rgb) noexcept {
  if (card_ == nullptr) return IoStatus::fault;
  return write_leds(LedColour{rgb[0], rgb[1], rgb[2]}) < 0 ? IoStatus::fault : IoStatus::ok;
}

}  // namespace aero2::hal
