segments:
  - {type: hold, duration_s: 2}
  - {type: square, duration_s: 10, amplitude_deg: 10}
