"""aero2.evaluate: summary.json's numbers for a configured controller, and a Python callable as a controller."""
import json
import math
import os
import subprocess
import tempfile
import unittest

import numpy as np

import aero2  # from the build tree; a missing module fails, never skips

SRC = os.environ["AERO2_SOURCE_DIR"]
BIN = os.environ["AERO2_BIN_DIR"]
SIM = os.path.join(SRC, "configs/sim.yaml")
# Fields that measure this machine, not the controller.
TIMING = {"compute_time_us", "wall_s"}


def without_timing(d):
    return {k: v for k, v in d.items() if k not in TIMING}


class Evaluate(unittest.TestCase):
    def test_controller_names_are_the_registry_s(self):
        # Every registered tracking controller, in registry order, as aero2-eval --list prints the registry: a
        # controller added to the tree (controllers/pid, when built) appears here without an edit.
        listed = subprocess.run([os.path.join(BIN, "aero2-eval"), "--config", SIM, "--list"], check=True,
                                capture_output=True, text=True).stdout.splitlines()
        registry = [line.split()[0] for line in listed if line.split()[1] != "experiment"]
        self.assertEqual(aero2.controller_names(), registry)
        self.assertEqual(registry[:4], ["lqi", "mpc", "ppo", "fast"])

    def test_same_numbers_as_aero2_eval_summary_json(self):
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([os.path.join(BIN, "aero2-eval"), "--config", SIM, "--controller", "lqi", "--out", out,
                            "--no-figures", "--no-csv", "--quiet"], check=True, stdout=subprocess.DEVNULL)
            with open(os.path.join(out, "summary.json")) as f:
                reference = json.load(f)["controllers"]["lqi"]
        ours = aero2.evaluate(SIM, "lqi")
        self.assertEqual(without_timing(ours), without_timing(reference))
        self.assertEqual(len(ours["steps"]), 8)
        self.assertFalse(ours["faulted"])
        self.assertEqual(ours["compute_time_us"]["updates"], reference["compute_time_us"]["updates"])

    def test_a_python_callable_is_run_and_applied_like_a_configured_controller(self):
        # A Python controller that replays the LQI's recorded voltages tick by tick (2 ms) must give the LQI's
        # runs exactly: the loop calls it at its period with the same inputs (checked on every call) and
        # applies its output as it applies the LQI's, so every number of the summary is the LQI's.
        lqi = aero2.evaluate(SIM, "lqi", samples=True)

        class Replay:
            def __init__(self, runs):
                self.runs, self.run, self.k = runs, None, 0
                self.order = ["profile80"] + [s for s in runs if s != "profile80"]
                self.index = -1

            def reset(self, inp):
                self.index += 1
                self.run = self.runs[self.order[self.index]]
                self.k = 0

            def __call__(self, inp):
                self.assertions(inp)
                u = self.run["voltage"][self.k]
                self.k += 1
                return u

            def assertions(self, inp):
                assert abs(inp.time_s - self.run["t_s"][self.k]) < 1e-12
                assert inp.pitch_rad == self.run["pitch_rad"][self.k]

        # The evaluation runs the profile first, then the steps in their order (one thread for Python).
        replay = Replay(lqi["runs"])
        ours = aero2.evaluate(SIM, replay, period_s=0.002, name="replay", samples=True)
        self.assertEqual(replay.index, 8)
        for run, data in lqi["runs"].items():
            self.assertTrue(np.array_equal(ours["runs"][run]["true_pitch_rad"], data["true_pitch_rad"]), run)
        self.assertEqual(ours["profile"], lqi["profile"])
        self.assertEqual(ours["steps"], lqi["steps"])

    def test_a_pd_at_20_ms_runs_at_its_period_and_tracks(self):
        calls = []

        class Pd:
            def reset(self, inp):
                self.previous = inp.pitch_rad

            def __call__(self, inp):
                calls.append(inp.time_s)
                rate = (inp.pitch_rad - self.previous) / 0.02
                self.previous = inp.pitch_rad
                hold = 0.8185 * math.sin(inp.reference_rad) / 0.0682
                return hold + 80.0 * (inp.reference_rad - inp.pitch_rad) - 40.0 * rate

        s = aero2.evaluate(SIM, Pd(), period_s=0.02, samples=True)
        self.assertFalse(s["faulted"])
        # 80 s at 20 ms: 4001 updates in the profile, 3501 in each 70-s step run.
        self.assertEqual(len(calls), 4001 + 8 * 3501)
        self.assertAlmostEqual(calls[1] - calls[0], 0.02)
        ran = s["runs"]["profile80"]["controller_ran"]
        self.assertEqual(int(ran.sum()), 4001)
        self.assertLess(s["profile"]["mean_abs_error_deg"], 5.0)  # seen 2.64°
        self.assertLess(s["mean_abs_steady_state_error_deg"], 0.1)  # the hold voltage is the model's exact one

    def test_errors(self):
        def boom(inp):
            raise ValueError("controller bug")

        with self.assertRaises(RuntimeError) as ctx:
            aero2.evaluate(SIM, boom, period_s=0.02)
        self.assertIn("controller bug", str(ctx.exception))
        with self.assertRaises(RuntimeError) as ctx:
            aero2.evaluate(SIM, lambda inp: float("nan"), period_s=0.02, name="nan")
        self.assertIn("non-finite", str(ctx.exception))
        with self.assertRaises(ValueError) as ctx:
            aero2.evaluate(SIM, lambda inp: 0.0, period_s=0.003)
        self.assertIn("whole multiple", str(ctx.exception))
        with self.assertRaises(ValueError):
            aero2.evaluate(SIM, lambda inp: 0.0)  # no period
        with self.assertRaises(aero2.ConfigError) as ctx:
            aero2.evaluate(SIM, "nosuch")
        self.assertIn("unknown controller 'nosuch'", str(ctx.exception))
        with tempfile.NamedTemporaryFile("w", suffix=".yaml") as bad:
            bad.write("loop:\n  base_period_ms: -1\n")
            bad.flush()
            with self.assertRaises(aero2.ConfigError) as ctx:
                aero2.evaluate(bad.name, "lqi")
            self.assertIn("base_period_ms", str(ctx.exception))
        with self.assertRaises(aero2.PolicyError) as ctx:
            aero2.Policy(SIM)  # not a safetensors file
        self.assertIn("sim.yaml", str(ctx.exception))


    def test_profiles_give_aero2_eval_profile_numbers(self):
        # evaluate(profiles=[...]) is aero2-eval --profile: the same profiles.json entry, timing aside.
        sine = os.path.join(SRC, "configs/references/sine_0.25hz.yaml")
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([os.path.join(BIN, "aero2-eval"), "--config", SIM, "--controller", "lqi", "--out", out,
                            "--profile", sine, "--profile", "step_20", "--no-figures", "--no-csv", "--quiet"],
                           check=True, stdout=subprocess.DEVNULL)
            with open(os.path.join(out, "profiles.json")) as f:
                reference = {p["name"]: p for p in json.load(f)["profiles"]}
        ours = aero2.evaluate(SIM, "lqi", profiles=[sine, "step_20"], samples=True)
        self.assertEqual(sorted(ours), ["sine_0.25hz", "step_20"])
        for name, entry in ours.items():
            run = entry.pop("run")
            self.assertEqual(entry.pop("limit_mean_abs_error_deg"), reference[name]["limit_mean_abs_error_deg"])
            self.assertEqual(entry.pop("duration_s"), reference[name]["duration_s"])
            self.assertEqual(without_timing(entry), without_timing(reference[name]["controllers"]["lqi"]))
            self.assertEqual(len(run["t_s"]), round(reference[name]["duration_s"] / 0.002) + 1)
        self.assertEqual(ours["sine_0.25hz"]["limit_ratio"], -1)  # no no-preview limit for a sine
        self.assertEqual(len(ours["step_20"]["steps"]), 1)
        self.assertGreater(ours["sine_0.25hz"]["mean_abs_error_deg"], 0.5)
        with self.assertRaises(aero2.ConfigError) as ctx:
            aero2.evaluate(SIM, "lqi", profiles=[os.path.join(SRC, "tests/data/profiles/csv_nan.csv")])
        self.assertIn("csv_nan.csv:3:", str(ctx.exception))
        with self.assertRaises(TypeError):
            aero2.evaluate(SIM, "lqi", profiles=sine)  # a string, not a list


if __name__ == "__main__":
    unittest.main()
