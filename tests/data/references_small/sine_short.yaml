# ctest eval.references_small: a short reference for aero2-eval --references (20 s).
description: 1 s at 0 deg, 18 s of sine at 0.5 Hz +-10 deg, 1 s at 0 deg
segments:
  - {type: hold, duration_s: 1}
  - {type: sine, amplitude_deg: 10, frequency_hz: 0.5, duration_s: 18}
  - {type: hold, duration_s: 1}
