// Registers the `preview` controller (preview_tracking_controller.hpp, docs/preview.md) with the controller
// registry, the way a controller beyond the built-in ones is added (docs/controllers.md). Opt-in: aero2-eval
// registers it for --references and --controller preview only, so that the paper's protocol run ("all"), its
// baseline and its time stay as they were (its plans cost seconds of CPU per run).
//
// It has no configuration section yet: the feedback and the fallback are controllers.fast's, the plan's
// voltage fraction and step the defaults of PreviewTrackingParams. Not real-time code.
#pragma once

namespace aero2::eval {

// Idempotent; thread-safe (the registry's lock).
void register_preview_controller();

}  // namespace aero2::eval
