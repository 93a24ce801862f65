segments:
  - {type: hold, duration_s: 2}
  - 5
