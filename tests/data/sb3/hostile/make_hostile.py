#!/usr/bin/env python3
"""Writes the hostile corpus for aero2-import-sb3 (docs/ppo.md, "Limits"): small files that each attack the
parser one way, and expected.json, the fragment each refusal's message must contain.

    /usr/bin/python3 tests/data/sb3/hostile/make_hostile.py tests/data/sb3/hostile

Standard library only (no torch): the pickles are assembled opcode by opcode (pickletools documents each),
because torch would never write most of them. Every file starts from a real fixture (tests/data/sb3/
tanh_64_64.zip, written by torch) so that it passes every check before the one it attacks; the acceptance
test (tests/python/test_sb3_import.py, test_hostile_corpus_is_refused_under_a_memory_cap) runs the
importer on each under `ulimit -v 1000000` and wants exit 2, a message, no traceback and under 5 s.

The cases come from issue 30's attack run (a pickle instruction after the tensor checks setting a negative
stride; 20,000 dimensions; a 35-KB file reaching 1.2 GB; one asking for 7.45 GiB; a 2.4-KB nested zip
inflating to 2.9 GB) and the other obvious ones (truncated zip, bad CRC, globals that run code, huge
strings, deep nesting, mismatched storage sizes, wrong dtype).
"""
import json
import os
import pickle
import struct
import sys
import zipfile
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
GOOD = os.path.join(HERE, "..", "tanh_64_64.zip")

# --- pickle opcodes (protocol 2 unless noted; Lib/pickletools.py describes each) ---------------------------
PROTO2, STOP, MARK, TUPLE, EMPTY_TUPLE, TUPLE1 = b"\x80\x02", b".", b"(", b"t", b")", b"\x85"
EMPTY_DICT, SETITEMS, REDUCE, BUILD, BINPERSID, NEWFALSE = b"}", b"u", b"R", b"b", b"Q", b"\x89"


def glob(module, name):
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def text(s):
    b = s.encode()
    return b"X" + struct.pack("<I", len(b)) + b


def integer(n):
    if 0 <= n < 256:
        return b"K" + bytes([n])
    if -(2**31) <= n < 2**31:
        return b"J" + struct.pack("<i", n)
    enc = pickle.encode_long(n)
    return b"\x8a" + bytes([len(enc)]) + enc


def tup(values):
    return MARK + b"".join(integer(v) for v in values) + TUPLE


def ordered_dict():
    return glob("collections", "OrderedDict") + EMPTY_TUPLE + REDUCE


def tensor(key="0", numel=1, offset=0, size=(1,), stride=(1,), storage="FloatStorage", storage_pickle=None):
    """torch._utils._rebuild_tensor_v2(('storage', torch.<storage>, key, 'cpu', numel), offset, size, stride,
    False, OrderedDict()) — what torch.save writes for one tensor."""
    storage_pickle = storage_pickle or glob("torch", storage)
    pid = MARK + text("storage") + storage_pickle + text(key) + text("cpu") + integer(numel) + TUPLE
    return (glob("torch._utils", "_rebuild_tensor_v2") + MARK + pid + BINPERSID + integer(offset) + tup(size)
            + tup(stride) + NEWFALSE + ordered_dict() + TUPLE + REDUCE)


def state_dict(*entries):
    """An OrderedDict pickle of (name bytes, value bytes) entries."""
    return PROTO2 + ordered_dict() + MARK + b"".join(text(k) + v for k, v in entries) + SETITEMS + STOP


def put(z, name, data, compress):
    """A member with a fixed date, so that the generator writes the same bytes every time."""
    z.writestr(zipfile.ZipInfo(name, date_time=(2026, 12, 22, 0, 0, 0)), data, compress_type=compress)


def torch_zip(pkl, storages=None, compress=zipfile.ZIP_STORED):
    """torch.save's zip: archive/data.pkl, archive/data/<key>, archive/version."""
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        put(z, "archive/data.pkl", pkl, compress)
        for key, raw in (storages or {"0": b"\x00\x00\x80\x3f"}).items():
            put(z, "archive/data/" + key, raw, compress)
        put(z, "archive/version", "3\n", compress)
    return buf.getvalue()


def good_members():
    with zipfile.ZipFile(GOOD) as z:
        return {n: z.read(n) for n in z.namelist()}


def model_zip(path, policy=None, data=None, compress=zipfile.ZIP_DEFLATED):
    """The good fixture's members with policy.pth and/or data replaced."""
    members = good_members()
    if policy is not None:
        members["policy.pth"] = policy
    if data is not None:
        members["data"] = data
    with zipfile.ZipFile(path, "w") as z:
        for n, b in members.items():
            put(z, n, b, compress)


def main(out):
    os.makedirs(out, exist_ok=True)
    expected = {}

    def case(name, fragment, policy=None, data=None, compress=zipfile.ZIP_DEFLATED):
        model_zip(os.path.join(out, name), policy, data, compress)
        expected[name] = fragment

    # Issue 30 case 5: a BUILD instruction after _rebuild_tensor_v2 returned rewrites the checked tensor —
    # size 4096 and stride −1 over a 4-byte storage (a 16-KB read before the buffer), or a stride of −2^40
    # (a segfault).
    def rebuilt_then(state):
        state_pkl = EMPTY_DICT + MARK + b"".join(text(k) + v for k, v in state.items()) + SETITEMS
        return torch_zip(state_dict(("log_std", tensor() + state_pkl + BUILD)))

    case("build_negative_stride_heap_read.zip", "BUILD",
         rebuilt_then({"size": tup((4096,)), "stride": tup((-1,))}))
    case("build_negative_stride_segfault.zip", "BUILD",
         rebuilt_then({"offset": integer(0), "size": tup((2,)), "stride": tup((-(2**40),))}))
    case("dims_20000.zip", "20000 dimensions",
         torch_zip(state_dict(("log_std", tensor(size=(1,) * 20000, stride=(1,) * 20000)))))
    # Case 6: a stride-0 tensor of 3e8 elements over one float (1.2 GB when copied), one of 2e9 (7.45 GiB),
    # and a pickle whose BINBYTES8 (protocol 4) declares 8e9 bytes: the C unpickler allocates before reading.
    case("stride0_1_2gb.zip", "elements",
         torch_zip(state_dict(("log_std", tensor(size=(300_000_000,), stride=(0,))))))
    case("stride0_7_45gib.zip", "elements",
         torch_zip(state_dict(("log_std", tensor(size=(2_000_000_000,), stride=(0,))))))
    case("binbytes8_7_45gib.zip", "bytes8",
         torch_zip(b"\x80\x04\x8e" + struct.pack("<Q", 8_000_000_000) + b"tiny" + STOP))
    # Case 6, nested: policy.pth (itself a zip, deflated in the outer zip) holds 29 storages of 99 MB of zeros
    # each, every one under a per-member limit of 100 MB; 2.9 GB in total from a few KB.
    numel = 99 * 1024 * 1024 // 4
    zeros = bytes(numel * 4)
    bomb = torch_zip(state_dict(*[(f"t{i}", tensor(str(i), numel, 0, (numel,), (1,))) for i in range(29)]),
                     {str(i): zeros for i in range(29)}, compress=zipfile.ZIP_DEFLATED)
    del zeros
    case("nested_zip_bomb.zip", "uncompressed", bomb)
    # The same within every per-member limit: 40 storages of 2 MiB (float64 zeros), each read for a one-element
    # tensor: 80 MiB in total, past the cap on all members together.
    numel = 2 * 1024 * 1024 // 8
    zeros = bytes(numel * 8)
    total = torch_zip(state_dict(*[(f"t{i}", tensor(str(i), numel, storage="DoubleStorage")) for i in range(40)]),
                      {str(i): zeros for i in range(40)}, compress=zipfile.ZIP_DEFLATED)
    case("nested_zip_total_80mib.zip", "all members together", total)
    # Structure: a truncated zip, a flipped byte (bad CRC), a compression method zipfile cannot read, a member
    # whose header declares 4 GB.
    def headers(raw, member):
        """Offsets of the local and the central header of one member."""
        found = []
        for sig, name_at in ((b"PK\x03\x04", 30), (b"PK\x01\x02", 46)):
            at = raw.index(sig)
            while not raw[at + name_at:].startswith(member.encode()):
                at = raw.index(sig, at + 4)
            found.append(at)
        return found

    with open(GOOD, "rb") as f:
        good = f.read()
    with open(os.path.join(out, "truncated.zip"), "wb") as f:
        f.write(good[: len(good) * 6 // 10])
    expected["truncated.zip"] = "not a Stable-Baselines3 zip"
    small = torch_zip(state_dict(("log_std", tensor())))
    model_zip(os.path.join(out, "bad_crc.zip"), small, compress=zipfile.ZIP_STORED)
    with open(os.path.join(out, "bad_crc.zip"), "r+b") as f:
        raw = bytearray(f.read())
        at = raw.index(b"archive/data.pkl", headers(raw, "policy.pth")[0]) + 100  # in policy.pth's data.pkl
        raw[at] ^= 0xFF
        f.seek(0)
        f.write(raw)
    expected["bad_crc.zip"] = "CRC"

    def patch_member(name, fn, what):
        model_zip(os.path.join(out, name), small, compress=zipfile.ZIP_STORED)
        with open(os.path.join(out, name), "r+b") as f:
            raw = bytearray(f.read())
            fn(raw)
            f.seek(0)
            f.write(raw)
        expected[name] = what

    def method_98(raw):  # PPMd: not a method SB3 or torch writes, nor one zipfile reads
        local, central = headers(raw, "policy.pth")
        struct.pack_into("<H", raw, local + 8, 98)
        struct.pack_into("<H", raw, central + 10, 98)

    patch_member("compression_method_98.zip", method_98, "compression method")

    def declares_4gb(raw):
        struct.pack_into("<I", raw, headers(raw, "policy.pth")[1] + 24, 0xFFFFFFF0)

    patch_member("declares_4gb.zip", declares_4gb, "bytes")
    # Globals that run code, by each opcode that looks a global up: GLOBAL, INST, STACK_GLOBAL (protocol 4).
    case("global_os_system.zip", "refusing the pickle global",
         torch_zip(PROTO2 + glob("os", "system") + MARK + text("touch /tmp/aero2-pwned") + TUPLE + REDUCE + STOP))
    case("global_builtins_eval.zip", "refusing the pickle global",
         torch_zip(PROTO2 + glob("builtins", "eval") + MARK + text("1+1") + TUPLE + REDUCE + STOP))
    case("inst_os_system.zip", "INST",
         torch_zip(MARK + text("touch /tmp/aero2-pwned") + b"ios\nsystem\n" + STOP))
    case("stack_global_exec.zip", "refusing",
         torch_zip(b"\x80\x04" + text("builtins") + text("exec") + b"\x93" + MARK + text("1") + TUPLE + REDUCE
                   + STOP))
    # Huge strings: one that declares 2^62 bytes (BINUNICODE8), one that really is 30 MB (deflates to 30 KB).
    case("string_declares_2_62.zip", "unicodestring8",
         torch_zip(b"\x80\x04\x8d" + struct.pack("<Q", 2**62) + b"abc" + STOP))
    case("string_30mb.zip", "data.pkl",
         torch_zip(state_dict(("x" * 30_000_000, tensor())), compress=zipfile.ZIP_DEFLATED))
    # Deep nesting: 100,000 tuples inside one another (no marks), 100,000 marks, 100,000 JSON arrays.
    case("pickle_tuples_100000_deep.zip", "nest",
         torch_zip(PROTO2 + ordered_dict() + EMPTY_TUPLE + TUPLE1 * 100_000 + tensor() + b"s" + STOP,
                   compress=zipfile.ZIP_DEFLATED))
    case("pickle_marks_100000_deep.zip", "nest",
         torch_zip(PROTO2 + MARK * 100_000 + TUPLE * 100_000 + STOP, compress=zipfile.ZIP_DEFLATED))
    case("json_100000_deep.zip", "nest", small, data=b"[" * 100_000 + b"]" * 100_000)
    case("json_33_deep.zip", "nest", small, data=b'{"a": ' + b"[" * 32 + b"]" * 32 + b"}")
    # One string that never closes, of 10^6 escaped quotes: a regex that strips strings before counting
    # brackets (this importer's first nesting check) takes quadratic time on it (40 KB: 129 s).
    case("json_escaped_quotes.zip", "not JSON", small, data=b'"' + b'\\"' * 1_000_000)
    # A memo index of 2^32 − 16 (LONG_BINPUT): the C unpickler grows its memo table to twice that (the
    # importer's memo is a dict: this pickle is an empty state dict, refused for its missing tensors).
    case("memo_index_4g.zip", "missing action_net.weight",
         torch_zip(PROTO2 + ordered_dict() + b"r" + struct.pack("<I", 0xFFFFFFF0) + STOP))
    # Storages: bytes that disagree with numel, a numel of 2^40, an offset past the end, a tensor reaching past
    # its storage.
    case("storage_short.zip", "bytes, expected",
         torch_zip(state_dict(("log_std", tensor(numel=16, size=(16,)))), {"0": bytes(16)}))
    case("storage_numel_2_40.zip", "elements",
         torch_zip(state_dict(("log_std", tensor(numel=2**40, size=(1,))))))
    case("offset_past_storage.zip", "past its storage",
         torch_zip(state_dict(("log_std", tensor(offset=5)))))
    case("tensor_past_storage.zip", "past its storage",
         torch_zip(state_dict(("log_std", tensor(size=(2,), stride=(1,))))))
    case("negative_stride.zip", "stride",
         torch_zip(state_dict(("log_std", tensor(numel=4, offset=3, size=(4,), stride=(-1,)))),
                   {"0": bytes(16)}))
    # dtypes: a LongStorage, a HalfStorage, and a BUILD that rewrites FloatStorage's dtype to Python objects.
    case("dtype_long.zip", "LongStorage", torch_zip(state_dict(("log_std", tensor(storage="LongStorage")))))
    case("dtype_half.zip", "HalfStorage", torch_zip(state_dict(("log_std", tensor(storage="HalfStorage")))))
    case("dtype_rewritten_by_build.zip", "BUILD",
         torch_zip(state_dict(("log_std", tensor(storage_pickle=glob("torch", "FloatStorage") + EMPTY_DICT + MARK
                                                 + text("dtype") + text("O") + SETITEMS + BUILD)))))

    with open(os.path.join(out, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1, sort_keys=True)
        f.write("\n")
    for name in sorted(expected):
        print(f"{os.path.getsize(os.path.join(out, name)):>8} {name}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else HERE)
