// A Python callable as an aero2 controller, for the evaluation protocol under the virtual clock
// (aero2.evaluate(config, callable, period_s=…), docs/python.md).
//
// Each update calls `callable(inp) -> volts` with an aero2.ControlInput (time_s, reference_rad, pitch_rad,
// pitch_rate_rad_s, applied_voltage); at every run's start `callable.reset(inp)` is called if it exists, so a
// stateful controller starts each run afresh. A Python exception or a result that is not a finite number is
// recorded (first one wins, `error()`) and the update returns a fault: the loop goes to its safe state
// (0 V) and the evaluation reports the run as faulted.
//
// NOT real-time safe: every call takes the interpreter lock and allocates. It is meant for aero2-eval's
// virtual clock only (the daemon never runs it); the evaluation runs all its runs on one thread
// (ControllerSource::serialised).
#pragma once

#include <pybind11/pybind11.h>

#include <memory>
#include <mutex>
#include <string>

#include "aero2/controllers/controller.hpp"

namespace aero2::python {

// The first error any PythonController of one evaluation met; shared between the per-run instances.
class ErrorSlot {
 public:
  void set(const std::string& text) {
    const std::lock_guard<std::mutex> lock(mutex_);
    if (text_.empty()) text_ = text;
  }
  std::string text() const {
    const std::lock_guard<std::mutex> lock(mutex_);
    return text_;
  }

 private:
  mutable std::mutex mutex_;
  std::string text_;
};

class PythonController final : public ctl::Controller {
 public:
  // `callable` is borrowed: the caller keeps it alive for the controller's lifetime (no reference counting
  // happens outside the interpreter lock).
  PythonController(pybind11::handle callable, double period_s, std::string name,
                   std::shared_ptr<ErrorSlot> errors)
      : callable_(callable), period_s_(period_s), name_(std::move(name)), errors_(std::move(errors)) {}

  std::string_view name() const noexcept override { return name_; }
  double period_s() const noexcept override { return period_s_; }
  bool bumpless() const noexcept override { return false; }
  void reset(const ctl::ControlInput& input) noexcept override;
  ctl::ControlOutput update(const ctl::ControlInput& input) noexcept override;

 private:
  pybind11::handle callable_;
  double period_s_;
  std::string name_;
  std::shared_ptr<ErrorSlot> errors_;
  bool failed_ = false;
};

}  // namespace aero2::python
