// The future of the reference, for a controller that plans ahead (preview_tracking_controller.hpp).
//
// A controller that uses a preview also implements PreviewConsumer; whoever is about to play a reference
// known in advance (the evaluation's runs, eval/src/evaluation.cpp) hands it over with give_preview() before
// activation. Kept apart from controller.hpp so that controllers without preview see nothing of it.
// Nothing here is real-time safe: a consumer plans (allocates, solves) in set_preview().
#pragma once

#include <vector>

#include "aero2/controllers/controller.hpp"

namespace aero2::ctl {

// r at loop time start_time_s + k·step_s, k = 0 … size − 1; after the last sample the reference holds its
// last value.
struct ReferencePreview {
  double start_time_s = 0.0;
  double step_s = 0.0;
  std::vector<double> reference_rad;  // empty: no preview (a set-point by hand)
};

class PreviewConsumer {
 public:
  virtual ~PreviewConsumer() = default;
  // Not real-time safe; before activation. An empty preview withdraws the previous one.
  virtual void set_preview(const ReferencePreview& preview) = 0;
};

// Hands the preview to `controller` if it takes one; returns whether it did.
inline bool give_preview(Controller& controller, const ReferencePreview& preview) {
  auto* consumer = dynamic_cast<PreviewConsumer*>(&controller);
  if (consumer == nullptr) return false;
  consumer->set_preview(preview);
  return true;
}

}  // namespace aero2::ctl
