#include "python_controller.hpp"

#include <cmath>

namespace py = pybind11;

namespace aero2::python {

void PythonController::reset(const ctl::ControlInput& input) noexcept {
  const py::gil_scoped_acquire gil;
  try {
    if (py::hasattr(callable_, "reset")) callable_.attr("reset")(input);
  } catch (const std::exception& e) {  // py::error_already_set, a failed cast
    errors_->set(name_ + ".reset: " + e.what());
    failed_ = true;
  }
}

ctl::ControlOutput PythonController::update(const ctl::ControlInput& input) noexcept {
  if (failed_) return {0.0, ctl::UpdateStatus::fault};
  const py::gil_scoped_acquire gil;
  try {
    const py::object result = callable_(input);
    const double volts = py::cast<double>(py::float_(result));
    if (!std::isfinite(volts)) {
      errors_->set(name_ + ": returned a non-finite voltage at t = " + std::to_string(input.time_s) + " s");
      failed_ = true;
      return {0.0, ctl::UpdateStatus::fault};
    }
    return {volts, ctl::UpdateStatus::ok};
  } catch (const std::exception& e) {
    errors_->set(name_ + ": at t = " + std::to_string(input.time_s) + " s: " + e.what());
    failed_ = true;
    return {0.0, ctl::UpdateStatus::fault};
  }
}

}  // namespace aero2::python
