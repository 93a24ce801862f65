#!/usr/bin/env python3
"""Rewrites machine-specific paths in a policy's safetensors metadata; the tensors stay bit for bit.

    scripts/rewrite_policy_metadata.py policies/*.safetensors
    scripts/rewrite_policy_metadata.py --activation tanh tests/data/ppo_sb3_reference.safetensors

The `command` and `train_config` entries written by older aero2-train builds carry absolute paths of the
machine a policy was trained on. This applies the rule aero2-train now follows (train::repository_path): a
path inside the repository is written relative to it (everything from its train/ or policies/ folder on), any
other absolute path keeps its file name only. Only the JSON header changes: the tensor entries (dtype, shape,
data_offsets, which are relative to the buffer) and the buffer bytes are checked to be identical afterwards,
and the file is replaced atomically. Prints what changed; a file without absolute paths is left untouched.

`--activation NAME` also adds the `activation` entry (tanh or relu) to a file that has none: the loader
refuses such files since issue 14 instead of assuming tanh. An existing, different activation is an error
(the tensors were trained with it; this script does not relabel a policy).
"""
import json
import os
import re
import struct
import sys

REPO_FOLDERS = ("train", "policies", "configs", "tests")


def relative(path):
    if not path.startswith("/"):
        return path
    parts = path.split("/")
    for i, part in enumerate(parts):
        if part in REPO_FOLDERS and i + 1 < len(parts):
            return "/".join(parts[i:])
    return parts[-1]


def rewrite_command(command):
    return " ".join(relative(word) for word in command.split(" "))


def read(path):
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n].decode("utf-8"))
    return header, data[8 + n :]


def main(args):
    activation = None
    if len(args) >= 2 and args[0] == "--activation":
        activation, args = args[1], args[2:]
        if activation not in ("tanh", "relu"):
            sys.exit(f"rewrite_policy_metadata: --activation {activation!r}: expected tanh or relu")
    for path in args:
        header, buffer = read(path)
        meta = header.get("__metadata__", {})
        new = dict(meta)
        if activation is not None:
            if "activation" not in new:
                new["activation"] = activation
            elif new["activation"] != activation:
                sys.exit(f"{path}: activation is {new['activation']!r}, not {activation!r}: refusing to relabel")
        if "command" in new:
            new["command"] = rewrite_command(new["command"])
        if "train_config" in new:
            new["train_config"] = relative(new["train_config"])
        if new == meta:
            print(f"{path}: nothing to change")
            continue
        for key in new:
            if key not in meta:
                print(f"{path}: {key}: added {new[key]!r}")
            elif new[key] != meta[key]:
                print(f"{path}: {key}: {meta[key]!r} -> {new[key]!r}")
        header["__metadata__"] = new
        text = json.dumps(header, separators=(",", ":")).encode("utf-8")
        text += b" " * ((8 - (8 + len(text)) % 8) % 8)  # the format pads the header with spaces
        tmp = path + ".tmp"
        with open(tmp, "wb") as out:
            out.write(struct.pack("<Q", len(text)) + text + buffer)
        check, check_buffer = read(tmp)
        tensors = {k: v for k, v in header.items() if k != "__metadata__"}
        assert check_buffer == buffer, "buffer changed"
        assert {k: v for k, v in check.items() if k != "__metadata__"} == tensors, "tensor entries changed"
        assert not re.search(r"(^| )/", json.dumps(check["__metadata__"].get("command", ""))), "path left"
        os.replace(tmp, path)


if __name__ == "__main__":
    main(sys.argv[1:])
