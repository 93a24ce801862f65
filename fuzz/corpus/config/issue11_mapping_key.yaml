loop:
  ? {x: 1}
  : 2
