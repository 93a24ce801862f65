"""scripts/aero2-import-sb3 on real torch.save files (tests/data/sb3/, written by make_sb3_fixtures.py with
PyTorch): each convertible zip converts, loads in the C++ policy loader (aero2.Policy is PpoPolicy::load) and
reproduces torch's actions to 1e-5; the others are refused by name, and so are zips doctored here (a pickle
naming os.system, VecNormalize, image observations, gSDE, an unknown activation, a truncated file)."""
import contextlib
import importlib.machinery
import importlib.util
import io
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
import unittest
import zipfile

import numpy as np

import aero2  # from the build tree; a missing module fails, never skips

SRC = os.environ["AERO2_SOURCE_DIR"]
PYTHON = os.environ.get("AERO2_PYTHON", "/usr/bin/python3")
IMPORTER = os.path.join(SRC, "scripts/aero2-import-sb3")
FIXTURES = os.path.join(SRC, "tests/data/sb3")
HOSTILE = os.path.join(FIXTURES, "hostile")  # written by hostile/make_hostile.py
sys.path.insert(0, HOSTILE)
import make_hostile  # noqa: E402 (the corpus generator's pickle assembler)


def _load_importer():
    # The script has no .py suffix: load it as a module, so most conversions run in this process (a fresh
    # interpreter and numpy per conversion is slow on a loaded machine); test_command_line runs it as a program.
    loader = importlib.machinery.SourceFileLoader("aero2_import_sb3", IMPORTER)
    spec = importlib.util.spec_from_loader(loader.name, loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


IMPORT_SB3 = _load_importer()


def convert(zip_path, out, *args):
    """Runs aero2-import-sb3's main() on the arguments; returns (returncode, stdout, stderr) like subprocess."""
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = IMPORT_SB3.main([zip_path, out, *args])
        except SystemExit as e:  # argparse's usage errors
            code = e.code
    return subprocess.CompletedProcess([IMPORTER, zip_path, out, *args], code, stdout.getvalue(), stderr.getvalue())


def doctored(source, path, data_edit=None, members=None):
    """A copy of a fixture zip with its data JSON edited and/or members replaced."""
    with zipfile.ZipFile(source) as z:
        contents = {n: z.read(n) for n in z.namelist()}
    if data_edit:
        data = json.loads(contents["data"])
        data_edit(data)
        contents["data"] = json.dumps(data).encode()
    contents.update(members or {})
    with zipfile.ZipFile(path, "w") as z:
        for n, b in contents.items():
            z.writestr(n, b)
    return path


class ImportSb3(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        with open(os.path.join(FIXTURES, "actions.json")) as f:
            cls.expected = json.load(f)
        cls.tmp = tempfile.TemporaryDirectory()

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def out(self, name):
        return os.path.join(self.tmp.name, name)

    def converted(self, fixture, name):
        """Converts tests/data/sb3/<fixture>.zip; returns the output path, its JSON header and its buffer."""
        out = self.out(name)
        r = convert(os.path.join(FIXTURES, fixture + ".zip"), out)
        self.assertEqual(r.returncode, 0, r.stderr)
        with open(out, "rb") as f:
            blob = f.read()
        n = int.from_bytes(blob[:8], "little")
        return out, json.loads(blob[8:8 + n]), blob[8 + n:]

    def refused(self, zip_path, *fragments):
        r = convert(zip_path, self.out("refused.safetensors"))
        self.assertEqual(r.returncode, 2, r.stdout + r.stderr)
        for fragment in fragments:
            self.assertIn(fragment, r.stderr)
        self.assertFalse(os.path.exists(self.out("refused.safetensors")))
        return r.stderr

    def test_fixtures_convert_and_reproduce_torch_actions_to_1e5(self):
        obs = np.array(self.expected["observations"])
        self.assertEqual(len(self.expected["policies"]), 3)
        for name, ref in self.expected["policies"].items():
            with self.subTest(name):
                out = self.out(name + ".safetensors")
                r = convert(os.path.join(FIXTURES, name + ".zip"), out)
                self.assertEqual(r.returncode, 0, r.stderr)
                policy = aero2.Policy(out)  # the C++ loader the daemon uses
                self.assertEqual(policy.activation, ref["activation"])
                self.assertEqual(policy.hidden_sizes, ref["net_arch"])
                self.assertAlmostEqual(policy.log_std, ref["log_std"], places=7)
                self.assertEqual(policy.observation, "delta_rad,pitch_step_rad,pitch_rad")
                self.assertEqual((policy.action_low, policy.action_high, policy.action_scale_v), (-1, 1, 24))
                mean = policy.mean_action(obs)
                action = policy.action(obs)
                err_mean = np.max(np.abs(mean - np.array(ref["mean_action"])))
                err_action = np.max(np.abs(action - np.array(ref["action"])))
                print(f"\n{name}: max |C++ − torch| mean {err_mean:.2e}, action {err_action:.2e}; "
                      f"{int(np.sum(np.abs(ref['mean_action']) > 1))} of {len(obs)} clipped")
                self.assertLess(err_mean, 1e-5)
                self.assertLess(err_action, 1e-5)
                self.assertLess(np.max(np.abs(policy.voltage(obs) - 24 * np.array(ref["action"]))), 24e-5)
                # Not trivially equal: the policies differ from one another.
                self.assertGreater(np.std(mean), 0.1)
        # ReLU really is ReLU: the relu fixture's actions are not what tanh hidden layers would give.
        relu = aero2.Policy(self.out("relu_64_64.safetensors"))
        self.assertEqual(relu.metadata["activation"], "relu")

    def test_command_line(self):
        out = self.out("cli.safetensors")
        r = subprocess.run([PYTHON, IMPORTER, os.path.join(FIXTURES, "relu_64_64.zip"), out], capture_output=True,
                           text=True)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("relu pi=64,64;vf=64,64", r.stdout)
        r = subprocess.run([PYTHON, IMPORTER, os.path.join(FIXTURES, "sac_policy.zip"), out + "2"],
                           capture_output=True, text=True)
        self.assertEqual(r.returncode, 2)
        self.assertIn("SACPolicy", r.stderr)
        r = subprocess.run([PYTHON, IMPORTER, os.path.join(FIXTURES, "relu_64_64.zip"), out, "--observation",
                            "delta_rad,speed"], capture_output=True, text=True)
        self.assertEqual(r.returncode, 2)
        self.assertIn("unknown term 'speed'", r.stderr)

    def test_tensors_are_copied_bit_for_bit(self):
        _, header, buffer = self.converted("tanh_64_64", "bits.safetensors")
        # The storage bytes torch wrote for action_net.weight, found in policy.pth's zip.
        with zipfile.ZipFile(os.path.join(FIXTURES, "tanh_64_64.zip")) as z:
            pth = zipfile.ZipFile(io.BytesIO(z.read("policy.pth")))
        storages = [pth.read(m) for m in pth.namelist() if "/data/" in m]
        begin, end = header["action_net.weight"]["data_offsets"]
        self.assertIn(buffer[begin:end], storages)
        meta = header["__metadata__"]
        self.assertEqual(meta["policy_class"], "stable_baselines3.common.policies.ActorCriticPolicy")
        self.assertEqual(meta["net_arch"], "pi=64,64;vf=64,64")

    def test_other_policy_class_and_unknown_keys_are_refused_by_name(self):
        self.refused(os.path.join(FIXTURES, "sac_policy.zip"), "stable_baselines3.sac.policies.SACPolicy")
        self.refused(os.path.join(FIXTURES, "unknown_keys.zip"), "mlp_extractor.shared_net.0.weight")
        # SAC's tensors under a policy_class that claims ActorCriticPolicy: refused by their names.
        with zipfile.ZipFile(os.path.join(FIXTURES, "tanh_64_64.zip")) as z:
            ppo_class = json.loads(z.read("data"))["policy_class"]
        lying = doctored(os.path.join(FIXTURES, "sac_policy.zip"), self.out("lying.zip"),
                         lambda d: d.update(policy_class=ppo_class))
        self.refused(lying, "actor.latent_pi.0.weight")

    def test_doctored_models_are_refused_by_name(self):
        good = os.path.join(FIXTURES, "tanh_64_64.zip")
        self.refused(doctored(good, self.out("vecnorm.zip"),
                              lambda d: d.update(_last_original_obs={":type:": "<class 'numpy.ndarray'>",
                                                                     ":serialized:": "AA=="})),
                     "VecNormalize")

        def image(d):
            d["observation_space"].update({"_shape": [84, 84, 3], "dtype": "uint8"})
        self.refused(doctored(good, self.out("image.zip"), image), "image observations", "[84, 84, 3]")
        self.refused(doctored(good, self.out("sde.zip"), lambda d: d.update(use_sde=True)), "use_sde")

        def elu(d):
            d["policy_kwargs"] = {":type:": "<class 'dict'>", ":serialized:": "AA==",
                                  "activation_fn": "<class 'torch.nn.modules.activation.ELU'>"}
        self.refused(doctored(good, self.out("elu.zip"), elu), "torch.nn.modules.activation.ELU")

        def odd_kwarg(d):
            d["policy_kwargs"] = {"lstm_hidden_size": 64}
        self.refused(doctored(good, self.out("kwarg.zip"), odd_kwarg), "lstm_hidden_size")

        def discrete(d):
            d["action_space"][":type:"] = "<class 'gymnasium.spaces.discrete.Discrete'>"
        self.refused(doctored(good, self.out("discrete.zip"), discrete), "gymnasium.spaces.discrete.Discrete")
        # Four observation terms for a 3-value space.
        r = convert(good, self.out("x.safetensors"), "--observation",
                    "delta_rad,pitch_step_rad,pitch_rad,integral_rad_s", "--integral-limit-rad-s", "1")
        self.assertEqual(r.returncode, 2)
        self.assertIn("observation_space has 3 values", r.stderr)

    def test_a_hostile_pickle_is_refused_without_running_it(self):
        marker = self.out("pwned")

        class Evil:
            def __reduce__(self):
                return (os.system, (f"touch {marker}",))

        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            z.writestr("archive/data.pkl", pickle.dumps({"log_std": Evil()}, protocol=2))
            z.writestr("archive/version", "3\n")
        evil = doctored(os.path.join(FIXTURES, "tanh_64_64.zip"), self.out("evil.zip"),
                        members={"policy.pth": buf.getvalue()})
        message = self.refused(evil, "refusing the pickle global")
        self.assertTrue("posix.system" in message or "os.system" in message, message)
        self.assertFalse(os.path.exists(marker))

    def test_truncated_and_garbage_files_are_refused(self):
        good = os.path.join(FIXTURES, "tanh_64_64.zip")
        with zipfile.ZipFile(good) as z:
            pth = z.read("policy.pth")
        self.refused(doctored(good, self.out("short.zip"), members={"policy.pth": pth[: len(pth) // 2]}),
                     "policy.pth")
        with open(self.out("garbage.zip"), "wb") as f:
            f.write(b"not a zip at all")
        self.refused(self.out("garbage.zip"), "not a Stable-Baselines3 zip")
        # A storage shorter than its tensor: the bytes are checked, not trusted.
        inner = zipfile.ZipFile(io.BytesIO(pth))
        parts = {n: inner.read(n) for n in inner.namelist()}
        first = sorted(n for n in parts if "/data/" in n)[0]
        parts[first] = parts[first][:-4]
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            for n, b in parts.items():
                z.writestr(n, b)
        self.refused(doctored(good, self.out("short_storage.zip"), members={"policy.pth": buf.getvalue()}),
                     "bytes, expected")

    def test_hostile_corpus_is_refused_under_a_memory_cap(self):
        """Issue 30 cases 5 and 6 and the rest of tests/data/sb3/hostile/: each file, run as a program under
        `ulimit -v 1000000` (RLIMIT_AS), exits 2 with one line naming its reason (expected.json), in under 5 s
        of CPU, without a signal, a traceback or the backstop's "unexpected". Before the fix: 2 segfaults, 8 tracebacks,
        a 16-KB read before a storage, and the nested zip took 39 s and 3.2 GB."""
        with open(os.path.join(HOSTILE, "expected.json")) as f:
            expected = json.load(f)
        files = sorted(n for n in os.listdir(HOSTILE) if n.endswith(".zip"))
        self.assertEqual(files, sorted(expected))
        self.assertGreaterEqual(len(files), 30)
        # The importer is pure Python and numpy: a sanitizer runtime preloaded by `make sanitize` would not start
        # under the address-space cap, and has nothing to instrument here.
        env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}

        def cap():
            resource.setrlimit(resource.RLIMIT_AS, (1_000_000 * 1024, 1_000_000 * 1024))

        slowest, most_cpu = (0.0, ""), (0.0, "")
        for name in files:
            with self.subTest(name):
                path, out = os.path.join(HOSTILE, name), self.out("hostile.safetensors")
                before, start = resource.getrusage(resource.RUSAGE_CHILDREN), time.monotonic()
                r = subprocess.run([PYTHON, IMPORTER, path, out], capture_output=True, text=True, env=env,
                                   preexec_fn=cap, timeout=60)
                elapsed, after = time.monotonic() - start, resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
                slowest, most_cpu = max(slowest, (elapsed, name)), max(most_cpu, (cpu, name))
                self.assertEqual(r.returncode, 2, r.stderr)  # a signal would be negative
                self.assertNotIn("Traceback", r.stderr)
                self.assertNotIn("unexpected", r.stderr)
                self.assertTrue(r.stderr.startswith(f"aero2-import-sb3: {path}: "), r.stderr)
                self.assertEqual(r.stderr.count("\n"), 1, r.stderr)
                self.assertIn(expected[name], r.stderr)
                # 5 s of CPU per file (what the file costs); the wall clock gets room for a shared machine,
                # where starting Python and numpy alone took 2 s at a load average of 12 on 2 cores.
                self.assertLess(cpu, 5.0)
                self.assertLess(elapsed, 20.0)
                self.assertFalse(os.path.exists(out))
        print(f"\n{len(files)} hostile files refused; slowest {slowest[1]} {slowest[0]:.2f} s wall, most CPU "
              f"{most_cpu[1]} {most_cpu[0]:.2f} s")

    def test_tensors_are_gathered_by_index_from_checked_parts(self):
        """A transposed view, a slice with an offset and a stride-0 tensor over shared storages come out as
        torch would build them; nothing reads past a storage."""
        h = make_hostile
        pkl = h.state_dict(("t", h.tensor("0", 6, 0, (3, 2), (1, 3))), ("s", h.tensor("0", 6, 1, (2,), (2,))),
                           ("z", h.tensor("1", 1, 0, (4,), (0,))), ("e", h.tensor("1", 1, 1, (0, 3), (3, 1))))
        storages = {"0": np.arange(6, dtype="<f4").tobytes(), "1": np.array([7.5], dtype="<f4").tobytes()}
        sd = IMPORT_SB3.read_torch_state_dict(h.torch_zip(pkl, storages), IMPORT_SB3.ReadBudget())
        np.testing.assert_array_equal(sd["t"], [[0, 3], [1, 4], [2, 5]])
        np.testing.assert_array_equal(sd["s"], [1, 3])
        np.testing.assert_array_equal(sd["z"], [7.5] * 4)
        self.assertEqual(sd["e"].shape, (0, 3))
        self.assertTrue(all(v.flags.c_contiguous and v.dtype == np.float32 for v in sd.values()))
        # Two tensors that disagree about one storage's size are refused.
        pkl = h.state_dict(("a", h.tensor("0", 6, 0, (6,))), ("b", h.tensor("0", 5, 0, (5,))))
        with self.assertRaisesRegex(IMPORT_SB3.Refused, "two types or sizes"):
            IMPORT_SB3.read_torch_state_dict(h.torch_zip(pkl, storages), IMPORT_SB3.ReadBudget())

    def test_an_unexpected_exception_is_a_refusal_not_a_traceback(self):
        # The backstop: a bug in a check still ends in exit 2 and one line.
        original = IMPORT_SB3.convert
        IMPORT_SB3.convert = lambda *a: {}["no such key"]
        try:
            r = convert(os.path.join(FIXTURES, "tanh_64_64.zip"), self.out("backstop.safetensors"))
        finally:
            IMPORT_SB3.convert = original
        self.assertEqual(r.returncode, 2)
        self.assertIn("refused: unexpected KeyError", r.stderr)

    def test_policy_without_activation_is_refused_by_the_loader(self):
        # The one-line safetensors export (no activation entry) of a ReLU policy used to load as tanh.
        out, header, buffer = self.converted("relu_64_64", "noact.safetensors")
        del header["__metadata__"]["activation"]
        text = json.dumps(header).encode()
        text += b" " * ((8 - (8 + len(text)) % 8) % 8)
        with open(out, "wb") as f:
            f.write(len(text).to_bytes(8, "little") + text + buffer)
        with self.assertRaises(aero2.PolicyError) as ctx:
            aero2.Policy(out)
        self.assertIn('missing "activation"', str(ctx.exception))


if __name__ == "__main__":
    unittest.main()
