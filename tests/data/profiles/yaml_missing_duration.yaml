segments:
  - {type: step, to_deg: 10}
