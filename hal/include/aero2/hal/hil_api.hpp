// The part of Quanser's HIL C API (libhil, Quanser's SDK for Linux) that the aero2 backend calls: its C types
// and function signatures, written from the documented API shape (Quanser's HIL C API documentation;
// docs/bench.md). No Quanser header is used or needed: the backend loads libhil at run time with dlopen and
// calls it through these pointer types, and tests/emulated_hil exports functions with exactly these
// signatures.
//
// Conventions of the API: every call returns t_error, negative = error (text via msg_get_error_messageA,
// which Quanser's common runtime library libquanser_common exports, not necessarily libhil itself);
// hil_watchdog_reload returns 1 when reloaded in time and 0 when the watchdog had expired.
#pragma once

#include <cstddef>
#include <cstdint>

namespace aero2::hil {

struct Card;  // opaque: libhil's own board state
using t_card = Card*;
struct Task;  // opaque: a hardware-timed task (reader) on a card
using t_task = Task*;
using t_int = std::int32_t;
using t_error = t_int;
using t_int32 = std::int32_t;
using t_uint32 = std::uint32_t;
using t_uint = t_uint32;
using t_boolean = char;  // 8-bit, 0 = false
using t_double = double;

// Digital output states for the watchdog's expiration state (a C enum: int-sized). Quanser's names, as in
// its C headers.
// NOLINTBEGIN(readability-identifier-naming)
enum t_digital_state : std::uint32_t {
  DIGITAL_STATE_LOW = 0,
  DIGITAL_STATE_HIGH = 1,
  DIGITAL_STATE_TRISTATE = 2,
};

// The clock a task runs on (Quanser's hil.h: SYSTEM_CLOCK_n are negative, HARDWARE_CLOCK_n = n).
enum t_clock : std::int32_t {
  SYSTEM_CLOCK_1 = -1,
  HARDWARE_CLOCK_0 = 0,
};

// What a task does when its buffer is full (Quanser's hil.h, in this order; ERROR is the default).
enum t_buffer_overflow_mode : std::uint32_t {
  BUFFER_MODE_ERROR_ON_OVERFLOW = 0,
  BUFFER_MODE_OVERWRITE_ON_OVERFLOW = 1,  // the oldest samples are overwritten and counted as overflows
  BUFFER_MODE_DISCARD_ON_OVERFLOW = 2,
};
// NOLINTEND(readability-identifier-naming)

// hil_task_start's num_samples for "run until stopped" (Quanser's examples pass -1).
inline constexpr t_uint32 kInfiniteSamples = 0xFFFFFFFFU;

static_assert(sizeof(t_clock) == 4 && sizeof(t_buffer_overflow_mode) == 4,
              "libhil passes C enums as 32 bits");
static_assert(sizeof(t_digital_state) == 4, "libhil passes t_digital_state as a 32-bit C enum");
static_assert(sizeof(t_boolean) == 1, "libhil's t_boolean is 8-bit");

extern "C" {
using hil_open_fn = t_error (*)(const char* card_type, const char* card_identifier, t_card* card);
using hil_close_fn = t_error (*)(t_card card);
using hil_read_encoder_fn = t_error (*)(t_card card, const t_uint32 channels[], t_uint32 num_channels,
                                        t_int32 buffer[]);
using hil_read_analog_fn = t_error (*)(t_card card, const t_uint32 channels[], t_uint32 num_channels,
                                       t_double buffer[]);
using hil_read_other_fn = t_error (*)(t_card card, const t_uint32 channels[], t_uint32 num_channels,
                                      t_double buffer[]);
using hil_write_analog_fn = t_error (*)(t_card card, const t_uint32 channels[], t_uint32 num_channels,
                                        const t_double buffer[]);
using hil_write_digital_fn = t_error (*)(t_card card, const t_uint32 lines[], t_uint32 num_lines,
                                         const t_boolean buffer[]);
using hil_write_other_fn = t_error (*)(t_card card, const t_uint32 channels[], t_uint32 num_channels,
                                       const t_double buffer[]);
using hil_set_encoder_counts_fn = t_error (*)(t_card card, const t_uint32 channels[], t_uint32 num_channels,
                                              const t_int32 buffer[]);
// One transaction for every input kind (the per-sample read Quanser's own drivers make); a null array with a
// count of 0 skips that kind.
using hil_read_fn = t_error (*)(t_card card, const t_uint32 analog_channels[], t_uint32 num_analog,
                                const t_uint32 encoder_channels[], t_uint32 num_encoder,
                                const t_uint32 digital_lines[], t_uint32 num_digital,
                                const t_uint32 other_channels[], t_uint32 num_other, t_double analog_buffer[],
                                t_int32 encoder_buffer[], t_boolean digital_buffer[],
                                t_double other_buffer[]);
// One transaction for every output kind (analog, PWM, digital, other).
using hil_write_fn = t_error (*)(t_card card, const t_uint32 analog_channels[], t_uint32 num_analog,
                                 const t_uint32 pwm_channels[], t_uint32 num_pwm,
                                 const t_uint32 digital_lines[], t_uint32 num_digital,
                                 const t_uint32 other_channels[], t_uint32 num_other,
                                 const t_double analog_buffer[], const t_double pwm_buffer[],
                                 const t_boolean digital_buffer[], const t_double other_buffer[]);
// A reader task: the board samples the channels on its own clock into a buffer of samples_in_buffer samples.
using hil_task_create_reader_fn = t_error (*)(t_card card, t_uint32 samples_in_buffer,
                                              const t_uint32 analog_channels[], t_uint32 num_analog,
                                              const t_uint32 encoder_channels[], t_uint32 num_encoder,
                                              const t_uint32 digital_lines[], t_uint32 num_digital,
                                              const t_uint32 other_channels[], t_uint32 num_other,
                                              t_task* task);
using hil_task_set_buffer_overflow_mode_fn = t_error (*)(t_task task, t_buffer_overflow_mode mode);
// Overflows (overwritten samples) since the task started.
using hil_task_get_buffer_overflows_fn = t_int (*)(t_task task);
using hil_task_start_fn = t_error (*)(t_task task, t_clock clock, t_double frequency, t_uint32 num_samples);
// Blocks until num_samples samples are in the buffer, copies them out (oldest first); returns the number
// read.
using hil_task_read_fn = t_int (*)(t_task task, t_uint32 num_samples, t_double analog_buffer[],
                                   t_int32 encoder_buffer[], t_boolean digital_buffer[],
                                   t_double other_buffer[]);
using hil_task_stop_fn = t_error (*)(t_task task);
using hil_task_delete_fn = t_error (*)(t_task task);
using hil_watchdog_set_analog_expiration_state_fn = t_error (*)(t_card card, const t_uint32 channels[],
                                                                t_uint32 num_channels,
                                                                const t_double voltages[]);
using hil_watchdog_set_digital_expiration_state_fn = t_error (*)(t_card card, const t_uint32 lines[],
                                                                 t_uint32 num_lines,
                                                                 const t_digital_state states[]);
using hil_watchdog_set_other_expiration_state_fn = t_error (*)(t_card card, const t_uint32 channels[],
                                                               t_uint32 num_channels,
                                                               const t_double values[]);
using hil_watchdog_start_fn = t_error (*)(t_card card, t_double timeout_s);
using hil_watchdog_reload_fn = t_error (*)(t_card card);
using hil_watchdog_stop_fn = t_error (*)(t_card card);
using hil_watchdog_clear_fn = t_error (*)(t_card card);
// Writes the text of an error code into buffer (length bytes, NUL-terminated); locale may be null.
using msg_get_error_messageA_fn = t_int (*)(const char* locale, t_error error_code, char* buffer,
                                            std::size_t length);
}

// The few error codes the backend tells apart (Quanser's published QERR_* numbers; a HIL call returns them
// negated). Every other error is reported with Quanser's text.
namespace errors {
inline constexpr t_error kWriteNotSupported = -504;  // QERR_HIL_WRITE_NOT_SUPPORTED: no combined hil_write
inline constexpr t_error kReadNotSupported = -439;   // QERR_HIL_READ_NOT_SUPPORTED: no combined hil_read
// QERR_HIL_WATCHDOG_SET_OTHER_EXPIRATION_STATE_NOT_SUPPORTED: the board has no expiration state for other
// outputs (hil.h: most cards do not), here the LED.
inline constexpr t_error kOtherExpirationNotSupported = -594;
// QERR_HIL_WATCHDOG_CLEAR: hil_watchdog_clear on a watchdog that had not expired ("nothing to clear"), the
// one error QUARC's generated code ignores from that call.
inline constexpr t_error kWatchdogClear = -599;
}  // namespace errors

// The Aero 2's channel map (Aero 2 user manual; Quanser's pal/products/aero2.py).
namespace aero2_channels {
inline constexpr t_uint32 kMotorEncoder0 = 0;
inline constexpr t_uint32 kMotorEncoder1 = 1;
inline constexpr t_uint32 kPitchEncoder = 2;
inline constexpr t_uint32 kYawEncoder = 3;
inline constexpr t_uint32 kMotorVoltage0 = 0;  // analog out, volts
inline constexpr t_uint32 kMotorVoltage1 = 1;
inline constexpr t_uint32 kAmpEnable0 = 0;  // digital out, 1 = enabled
inline constexpr t_uint32 kAmpEnable1 = 1;
inline constexpr t_uint32 kMotorCurrent0 = 0;  // analog in, amps
inline constexpr t_uint32 kMotorCurrent1 = 1;
inline constexpr t_uint32 kPitchRate = 14002;  // other in, counts/s at the pitch encoder's scaling
inline constexpr t_uint32 kAccelX = 4000;      // other in, m/s²: the beam's accelerometer (x, y, z)
inline constexpr t_uint32 kAccelY = 4001;
inline constexpr t_uint32 kAccelZ = 4002;
inline constexpr t_uint32 kLedRed = 11000;  // other out, 0..1
inline constexpr t_uint32 kLedGreen = 11001;
inline constexpr t_uint32 kLedBlue = 11002;
}  // namespace aero2_channels

}  // namespace aero2::hil
