segments:
  - {type: ramp, duration_s: 2, to_deg: 10, rate_deg_s: 5}
