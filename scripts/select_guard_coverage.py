#!/usr/bin/env python3
"""How often the select guard would refuse a `select` during the paper's 80-s profile: for each
controller's profile80 CSV written by aero2-eval, the fraction of ticks at which the loop's guard
(rt/src/control_loop.cpp) refuses, by its two limits, over the whole run and in steady state (more than
5 s after a reference change of the 10-s segments).

    build/bin/aero2-eval --config configs/sim.yaml --out DIR --no-figures
    scripts/select_guard_coverage.py DIR [MAX_RATE_DEG_S [MAX_BRAKING_RATE_DEG_S [VOLTAGE_LIMIT]]]
                                                               (defaults 40, 15 and 24, configs/sim.yaml's)

The rate is the guard's: the measured pitch's change over the last 20 ms; "braking at the limit" is the
previous tick's voltage against that rate at 99 % of the voltage limit or more."""
import csv
import pathlib
import sys


def coverage(path, max_rate, max_braking, voltage_limit):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    t = [float(r["t_s"]) for r in rows]
    pitch = [float(r["pitch_measured_deg"]) for r in rows]
    volts = [float(r["voltage_v"]) for r in rows]
    dt = t[1] - t[0]
    window = max(1, round(0.02 / dt))
    counts = {"ticks": 0, "fast": 0, "braking": 0, "steady": 0, "steady_refused": 0}
    for i in range(window, len(rows)):
        rate = (pitch[i] - pitch[i - window]) / (window * dt)
        fast = max_rate > 0 and abs(rate) > max_rate
        applied = volts[i - 1]
        at_limit = applied * rate < 0 and abs(applied) >= 0.99 * voltage_limit
        braking = not fast and max_braking > 0 and at_limit and abs(rate) > max_braking
        counts["ticks"] += 1
        counts["fast"] += fast
        counts["braking"] += braking
        if t[i] % 10.0 > 5.0:
            counts["steady"] += 1
            counts["steady_refused"] += fast or braking
    return counts


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    out = pathlib.Path(sys.argv[1])
    max_rate = float(sys.argv[2]) if len(sys.argv) > 2 else 40.0
    max_braking = float(sys.argv[3]) if len(sys.argv) > 3 else 15.0
    voltage_limit = float(sys.argv[4]) if len(sys.argv) > 4 else 24.0
    files = sorted(out.glob("*_profile80.csv"))
    if not files:
        sys.exit(f"no *_profile80.csv in {out} (run aero2-eval without --no-csv)")
    print(f"| controller | refused: faster than {max_rate:g} deg/s | refused: braked at the limit, faster than "
          f"{max_braking:g} deg/s | refused in steady state |")
    print("|---|---|---|---|")
    for path in files:
        c = coverage(path, max_rate, max_braking, voltage_limit)
        name = path.name[: -len("_profile80.csv")]
        print(f"| {name} | {100 * c['fast'] / c['ticks']:.1f} % | {100 * c['braking'] / c['ticks']:.1f} % "
              f"| {100 * c['steady_refused'] / max(1, c['steady']):.2f} % |")


if __name__ == "__main__":
    main()
