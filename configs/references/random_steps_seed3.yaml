# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).
description: random steps, targets uniform in [-40, 40] deg, holds uniform 3-6 s, random.Random(3)
segments:
  - {type: hold, duration_s: 3}
  - {type: step, to_deg: -21, duration_s: 4.6}
  - {type: step, to_deg: -10.4, duration_s: 4.8}
  - {type: step, to_deg: 10.1, duration_s: 3.2}
  - {type: step, to_deg: -38.9, duration_s: 5.5}
  - {type: step, to_deg: -19.3, duration_s: 3.7}
  - {type: step, to_deg: 39.7, duration_s: 4.4}
  - {type: step, to_deg: 26.9, duration_s: 4.4}
  - {type: step, to_deg: 11.1, duration_s: 3.5}
  - {type: step, to_deg: 10.8, duration_s: 5.6}
  - {type: step, to_deg: 1.9, duration_s: 5.2}
  - {type: step, to_deg: 13.7, duration_s: 3.2}
  - {type: step, to_deg: 20.7, duration_s: 4.8}
  - {type: step, to_deg: -15.9, duration_s: 3.1}
  - {type: step, to_deg: 29.2, duration_s: 4.4}
  - {type: step, to_deg: 0, duration_s: 5}
