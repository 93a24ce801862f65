#include "aero2/eval/preview_registration.hpp"

#include <memory>

#include "aero2/controllers/preview_tracking_controller.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::eval {

void register_preview_controller() {
  if (config::find_controller("preview")) return;
  config::ControllerEntry entry;
  entry.name = "preview";
  entry.description =
      "plans the preview-optimal trajectory of a known reference and follows it; `fast` otherwise "
      "(docs/preview.md)";
  entry.make = [](const config::SystemConfig& c) -> std::unique_ptr<ctl::Controller> {
    ctl::PreviewTrackingParams p;
    p.fast = c.fast;
    return std::make_unique<ctl::PreviewTrackingController>(p);
  };
  // Its plan takes the process-wide MUMPS mutex itself (mumps_lock.hpp): its runs may share a process.
  entry.costly = true;  // seconds of planning per run: scheduled first
  config::register_controller(std::move(entry));
}

}  // namespace aero2::eval
