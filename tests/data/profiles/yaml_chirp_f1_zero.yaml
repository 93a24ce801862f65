segments:
  - {type: hold, duration_s: 2}
  - {type: chirp, duration_s: 40, amplitude_deg: 10, f0_hz: 0.05, f1_hz: 0}
