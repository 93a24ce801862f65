# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).
description: exponential chirp 0.05 -> 1 Hz, +-10 deg, 19 whole cycles
segments:
  - {type: hold, duration_s: 2}
  - {type: chirp, duration_s: 59.914645, amplitude_deg: 10, f0_hz: 0.05, f1_hz: 1, sweep: exponential}
  - {type: hold, duration_s: 2}
