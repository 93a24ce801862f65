# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).
description: triangle wave between -30 and +30 deg at 20 deg/s
segments:
  - {type: hold, duration_s: 2}
  - {type: ramp, duration_s: 1.5, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 3, to_deg: -30}
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: ramp, duration_s: 1.5, to_deg: 0}
  - {type: hold, duration_s: 2}
