# 30° + 30°·sin reaches 60°, beyond the default envelope (±58° in configs/sim.yaml)
segments:
  - {type: ramp, duration_s: 3, to_deg: 30}
  - {type: sine, duration_s: 20, amplitude_deg: 30, frequency_hz: 0.1}
