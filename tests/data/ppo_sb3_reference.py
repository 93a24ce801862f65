#!/usr/bin/env python3
"""Writes an SB3-shaped PPO policy file and reference actions, independently of the C++ code.

Python standard library only (no numpy or torch on the build machines): the weights come from a fixed
xorshift generator, are rounded to float32 with struct, and are written as safetensors by hand (8-byte
little-endian header length, JSON header, raw little-endian buffer) with the exact names and shapes of
Stable-Baselines3's `model.policy.state_dict()` for MlpPolicy with a 3-D observation and a 1-D action
(Stable-Baselines3's ActorCriticPolicy; docs/ppo.md). The reference forward pass is written here from the definition (y = x·Wᵀ + b, tanh hidden
layers, linear action head, deterministic action = clip(mean)), not from the C++ implementation.

    python3 tests/data/ppo_sb3_reference.py tests/data

writes ppo_sb3_reference.safetensors and ppo_sb3_reference.json (observations and expected outputs).
"""
import json
import math
import struct
import sys
from pathlib import Path

OBS, HIDDEN, ACT = 3, 64, 1
ACTION_LOW, ACTION_HIGH, SCALE_V = -1.0, 1.0, 24.0


class XorShift:
    def __init__(self, seed):
        self.s = seed & 0xFFFFFFFFFFFFFFFF

    def uniform(self, lo, hi):
        x = self.s
        x ^= (x << 13) & 0xFFFFFFFFFFFFFFFF
        x ^= x >> 7
        x ^= (x << 17) & 0xFFFFFFFFFFFFFFFF
        self.s = x
        return lo + (hi - lo) * ((x >> 11) / float(1 << 53))


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def matrix(rng, rows, cols, spread):
    return [[f32(rng.uniform(-spread, spread)) for _ in range(cols)] for _ in range(rows)]


def vector(rng, n, spread):
    return [f32(rng.uniform(-spread, spread)) for _ in range(n)]


def build_state_dict():
    rng = XorShift(0x5EED5B3)
    sd = {}  # name -> (shape, row-major values), in SB3's state_dict order
    sd["log_std"] = ([ACT], [f32(-0.7)])
    for net in ("policy_net", "value_net"):
        w0 = matrix(rng, HIDDEN, OBS, 1.5)
        sd[f"mlp_extractor.{net}.0.weight"] = ([HIDDEN, OBS], [v for row in w0 for v in row])
        sd[f"mlp_extractor.{net}.0.bias"] = ([HIDDEN], vector(rng, HIDDEN, 0.3))
        w2 = matrix(rng, HIDDEN, HIDDEN, 0.3)
        sd[f"mlp_extractor.{net}.2.weight"] = ([HIDDEN, HIDDEN], [v for row in w2 for v in row])
        sd[f"mlp_extractor.{net}.2.bias"] = ([HIDDEN], vector(rng, HIDDEN, 0.3))
    sd["action_net.weight"] = ([ACT, HIDDEN], vector(rng, HIDDEN, 0.4))
    sd["action_net.bias"] = ([ACT], vector(rng, ACT, 0.1))
    sd["value_net.weight"] = ([1, HIDDEN], vector(rng, HIDDEN, 0.4))
    sd["value_net.bias"] = ([1], vector(rng, 1, 0.1))
    return sd


def write_safetensors(path, sd, metadata):
    header, blobs, offset = {}, [], 0
    for name, (shape, values) in sd.items():
        blob = struct.pack("<%df" % len(values), *values)
        header[name] = {"dtype": "F32", "shape": shape, "data_offsets": [offset, offset + len(blob)]}
        blobs.append(blob)
        offset += len(blob)
    header["__metadata__"] = metadata
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - (8 + len(text)) % 8) % 8)  # the reference writer pads to 8 bytes
    Path(path).write_bytes(struct.pack("<Q", len(text)) + text + b"".join(blobs))


def layer(x, w, b, rows, cols):
    return [b[j] + sum(w[j * cols + i] * x[i] for i in range(cols)) for j in range(rows)]


def mean_action(sd, obs):
    h = [math.tanh(v) for v in layer(obs, sd["mlp_extractor.policy_net.0.weight"][1],
                                     sd["mlp_extractor.policy_net.0.bias"][1], HIDDEN, OBS)]
    h = [math.tanh(v) for v in layer(h, sd["mlp_extractor.policy_net.2.weight"][1],
                                     sd["mlp_extractor.policy_net.2.bias"][1], HIDDEN, HIDDEN)]
    return layer(h, sd["action_net.weight"][1], sd["action_net.bias"][1], ACT, HIDDEN)[0]


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    sd = build_state_dict()
    metadata = {
        "format": "aero2-ppo-policy-1",
        "observation": "delta_rad,pitch_step_rad,pitch_rad",
        "period_s": "0.1",
        "action_low": str(ACTION_LOW),
        "action_high": str(ACTION_HIGH),
        "action_scale_v": str(SCALE_V),
        "activation": "tanh",
        "trained_on": "nothing: fixed pseudo-random weights written by tests/data/ppo_sb3_reference.py",
    }
    write_safetensors(out / "ppo_sb3_reference.safetensors", sd, metadata)
    rng = XorShift(12345)
    observations = [[0.0, 0.0, 0.0]]
    for _ in range(31):
        observations.append([rng.uniform(-1.2, 1.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.8, 0.8)])
    means = [mean_action(sd, o) for o in observations]
    voltages = [SCALE_V * min(max(m, ACTION_LOW), ACTION_HIGH) for m in means]
    ref = {"generator": "tests/data/ppo_sb3_reference.py", "observations": observations, "mean_action": means,
           "voltage": voltages, "log_std": sd["log_std"][1][0]}
    (out / "ppo_sb3_reference.json").write_text(json.dumps(ref, indent=1) + "\n")
    clipped = sum(1 for m in means if m < ACTION_LOW or m > ACTION_HIGH)
    print(f"wrote {len(observations)} reference observations ({clipped} with a clipped action)")


if __name__ == "__main__":
    main()
