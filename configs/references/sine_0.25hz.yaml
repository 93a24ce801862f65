# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).
description: sine 0.25 Hz, +-20 deg, 60 s (whole periods)
segments:
  - {type: hold, duration_s: 2}
  - {type: sine, duration_s: 60, amplitude_deg: 20, frequency_hz: 0.25}
  - {type: hold, duration_s: 2}
