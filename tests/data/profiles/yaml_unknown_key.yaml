segments:
  - {type: hold, duration_s: 2}
  - {type: step, duration_s: 5, to_deg: 10, amplitude_deg: 3}
