// A board that times the loop itself: its hardware clock samples the inputs at the loop rate, and the loop
// runs when the next sample is there (Quanser's hardware-timed reader task, `rt.clock: hardware`). The
// real-time runner (rt::RealtimeRunner::use_sample_clock) calls these instead of sleeping on the CPU clock.
#pragma once

#include <cstdint>

namespace aero2::hal {

class SampleClock {
 public:
  // Creates the board's reader task at 1/period_s (not started yet). Not real-time safe; throws hal::Error
  // with the cause. Call after configure(), before the loop.
  virtual void prepare_sample_clock(double period_s) = 0;

  // Blocks until the board's next sample is in and keeps it for the next read(). The first call starts the
  // task. Returns the samples the board overwrote since the previous call (OVERWRITE_ON_OVERFLOW: the
  // process was too late for them; each is one skipped base period). A failure is kept and the next read()
  // trips with it; then 0 is returned. Real-time safe (only the HIL calls).
  virtual std::uint64_t wait_sample() noexcept = 0;

 protected:
  ~SampleClock() = default;
};

}  // namespace aero2::hal
