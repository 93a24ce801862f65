segments:
  - {type: hold, duration_s: 2}
  - {type: ramp, duration_s: -4, to_deg: 20}
