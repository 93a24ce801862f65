segments:
  - {type: hold, duration_s: 500}
  - {type: step, duration_s: 200, to_deg: 10}
