segments:
  - {type: sine, duration_s: 10, amplitude_deg: .nan, frequency_hz: 0.5}
