# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).
description: random steps, targets uniform in [-40, 40] deg, holds uniform 3-6 s, random.Random(2)
segments:
  - {type: hold, duration_s: 3}
  - {type: step, to_deg: 36.5, duration_s: 5.8}
  - {type: step, to_deg: -35.5, duration_s: 3.3}
  - {type: step, to_deg: 26.8, duration_s: 5.2}
  - {type: step, to_deg: 13.6, duration_s: 3.9}
  - {type: step, to_deg: 8.5, duration_s: 4.8}
  - {type: step, to_deg: 6.5, duration_s: 3.5}
  - {type: step, to_deg: -5.5, duration_s: 4.2}
  - {type: step, to_deg: 17.8, duration_s: 6}
  - {type: step, to_deg: 36, duration_s: 4.6}
  - {type: step, to_deg: -4.4, duration_s: 3.8}
  - {type: step, to_deg: -37.1, duration_s: 3.1}
  - {type: step, to_deg: -2.8, duration_s: 4}
  - {type: step, to_deg: -9.6, duration_s: 5.7}
  - {type: step, to_deg: 0, duration_s: 5}
