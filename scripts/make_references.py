#!/usr/bin/env python3
"""Writes issue 29's reference set, configs/references/*.yaml (docs/evaluation.md, "The reference set").

    scripts/make_references.py [--out configs/references]

The files are the record: this script is how they were made, and running it again writes them byte for byte
(the random steps come from Python's random.Random with the seeds 1, 2, 3, which is stable across versions for
random() and uniform()). Every profile starts at rest at 0 deg and lasts 50-70 s:

- random_steps_seed{1,2,3}: 3 s at 0 deg, then steps to uniform targets in [-40, 40] deg (0.1 deg) each held a
  uniform 3-6 s (0.1 s), until 60 s have passed, then back to 0 deg for 5 s;
- sine_0.1hz (+-30 deg), sine_0.25hz (+-20 deg), sine_0.5hz (+-10 deg): 2 s at 0 deg, 60 s of sine (whole
  periods, so it ends at 0 deg), 2 s at 0 deg;
- ramp_{5,10,15,20}dps: triangle waves between -30 and +30 deg at that rate, 2 s at 0 deg before, ramping
  for about 48 s and back to 0 deg, 2 s at 0 deg after;
- chirp_0.05-1hz: 2 s at 0 deg, an exponential chirp 0.05 -> 1 Hz of +-10 deg over 19 whole cycles
  (59.91 s), 2 s at 0 deg.
"""
import argparse
import math
import pathlib
import random

HEADER = "# Issue 29's reference set: written by scripts/make_references.py (do not edit; run it again).\n"


def write(out, name, description, segments):
    lines = [HEADER, f"description: {description}\n", "segments:\n"]
    for s in segments:
        fields = ", ".join(f"{k}: {v}" for k, v in s.items())
        lines.append(f"  - {{{fields}}}\n")
    (out / f"{name}.yaml").write_text("".join(lines))


def fmt(x, digits=6):
    text = f"{x:.{digits}f}".rstrip("0").rstrip(".")
    return text if text not in ("-0", "") else "0"


def random_steps(seed):
    rng = random.Random(seed)
    segs = [{"type": "hold", "duration_s": 3}]
    t = 3.0
    while t < 60.0:
        target = round(rng.uniform(-40.0, 40.0), 1)
        hold = round(rng.uniform(3.0, 6.0), 1)
        segs.append({"type": "step", "to_deg": fmt(target), "duration_s": fmt(hold)})
        t += hold
    segs.append({"type": "step", "to_deg": 0, "duration_s": 5})
    return segs


def sine(frequency, amplitude):
    return [{"type": "hold", "duration_s": 2},
            {"type": "sine", "duration_s": 60, "amplitude_deg": fmt(amplitude), "frequency_hz": fmt(frequency)},
            {"type": "hold", "duration_s": 2}]


def triangle(rate, edge=30.0, ramping_s=48.0):
    segs = [{"type": "hold", "duration_s": 2}]
    at, t, up = 0.0, 0.0, True
    while t < ramping_s - 1e-9:
        to = edge if up else -edge
        d = abs(to - at) / rate
        segs.append({"type": "ramp", "duration_s": fmt(d), "to_deg": fmt(to)})
        at, t, up = to, t + d, not up
    segs.append({"type": "ramp", "duration_s": fmt(abs(at) / rate), "to_deg": 0})
    segs.append({"type": "hold", "duration_s": 2})
    return segs


def chirp(f0=0.05, f1=1.0, amplitude=10.0, cycles=19):
    # Exponential sweep: phase(T) = 2 pi T (f1 - f0) / ln(f1 / f0); whole cycles end it at 0 deg.
    duration = cycles * math.log(f1 / f0) / (f1 - f0)
    return [{"type": "hold", "duration_s": 2},
            {"type": "chirp", "duration_s": fmt(duration), "amplitude_deg": fmt(amplitude), "f0_hz": fmt(f0),
             "f1_hz": fmt(f1), "sweep": "exponential"},
            {"type": "hold", "duration_s": 2}]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent.parent / "configs" / "references"))
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for seed in (1, 2, 3):
        write(out, f"random_steps_seed{seed}",
              f"random steps, targets uniform in [-40, 40] deg, holds uniform 3-6 s, random.Random({seed})",
              random_steps(seed))
    for f, a in ((0.1, 30.0), (0.25, 20.0), (0.5, 10.0)):
        write(out, f"sine_{fmt(f)}hz", f"sine {fmt(f)} Hz, +-{fmt(a)} deg, 60 s (whole periods)", sine(f, a))
    for rate in (5, 10, 15, 20):
        write(out, f"ramp_{rate}dps", f"triangle wave between -30 and +30 deg at {rate} deg/s", triangle(rate))
    write(out, "chirp_0.05-1hz", "exponential chirp 0.05 -> 1 Hz, +-10 deg, 19 whole cycles", chirp())


if __name__ == "__main__":
    main()
