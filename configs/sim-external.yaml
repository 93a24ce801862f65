# configs/sim.yaml's bench with an external controller: the PD of examples/external/pd.py, started by aero2
# in this file's folder and spoken to over a Unix socket (docs/external.md).
#   build/bin/aero2-eval --config configs/sim-external.yaml --controller external --out results/external
plant:
  encoder_counts_per_rev: 2048
  seed: 1

controller: external

controllers:
  external:
    socket: /tmp/aero2-external.sock
    period_ms: 10
    deadline_fraction: 0.5
    on_miss: lqi
    command: [python3, ../examples/external/pd.py, --kp, "200", --kd, "60"]
