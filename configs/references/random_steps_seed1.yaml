# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).
description: random steps, targets uniform in [-40, 40] deg, holds uniform 3-6 s, random.Random(1)
segments:
  - {type: hold, duration_s: 3}
  - {type: step, to_deg: -29.3, duration_s: 5.5}
  - {type: step, to_deg: 21.1, duration_s: 3.8}
  - {type: step, to_deg: -0.4, duration_s: 4.3}
  - {type: step, to_deg: 12.1, duration_s: 5.4}
  - {type: step, to_deg: -32.5, duration_s: 3.1}
  - {type: step, to_deg: 26.9, duration_s: 4.3}
  - {type: step, to_deg: 21, duration_s: 3}
  - {type: step, to_deg: -4.4, duration_s: 5.2}
  - {type: step, to_deg: -21.7, duration_s: 5.8}
  - {type: step, to_deg: 32.1, duration_s: 3.1}
  - {type: step, to_deg: -38, duration_s: 4.6}
  - {type: step, to_deg: 35.1, duration_s: 4.1}
  - {type: step, to_deg: -22.7, duration_s: 4.3}
  - {type: step, to_deg: -37.7, duration_s: 3.7}
  - {type: step, to_deg: 0, duration_s: 5}
