"""The Python environment is aero2-train's environment, and its rollout of the shipped paper policy is
aero2-eval's PPO run: the same pitch at every 0.1-s step to 1e-9 rad (same plant code, same seed)."""
import csv
import math
import os
import subprocess
import tempfile
import unittest

import numpy as np

import aero2  # from the build tree (PYTHONPATH=build/python); a missing module fails, never skips

SRC = os.environ["AERO2_SOURCE_DIR"]
BIN = os.environ["AERO2_BIN_DIR"]
PAPER_TRAIN = os.path.join(SRC, "train/configs/ppo_paper.yaml")
SIM = os.path.join(SRC, "configs/sim.yaml")
POLICY = os.path.join(SRC, "policies/ppo_paper.safetensors")
DEG = 180.0 / math.pi


def rollout(policy, dtype=np.float64):
    """The paper policy in the paper environment for one episode: measured and true pitch and the voltage
    at every 0.1-s step (index k = time 0.1·k s)."""
    env = aero2.PitchEnv(config=PAPER_TRAIN, seed=0, dtype=dtype)
    obs, info = env.reset(seed=0)
    measured, true, volts = [float(obs[2])], [info["true_pitch_rad"]], []
    truncated = False
    steps = 0
    while not truncated:
        obs, reward, terminated, truncated, info = env.step([policy.action(obs)])
        assert not terminated
        steps += 1
        measured.append(info["pitch_rad"])
        true.append(info["true_pitch_rad"])
        volts.append(info["voltage"])
    return steps, np.array(measured), np.array(true), np.array(volts)


class PaperEnvironment(unittest.TestCase):
    def test_rollout_reproduces_aero2_eval_ppo_profile_to_1e9(self):
        policy = aero2.Policy(POLICY)
        steps, measured, true, volts = rollout(policy)
        self.assertEqual(steps, 800)  # the 80-s profile at 0.1 s
        out_dir = tempfile.TemporaryDirectory()  # kept for aero2.evaluate below
        self.addCleanup(out_dir.cleanup)
        out = out_dir.name
        # The environment is the plant without the loop's safety filter (docs/safety.md), which changes the
        # paper PPO's 80-s run in 45 ticks: compare with the filter off.
        with open(SIM) as f:
            text = f.read().replace("../policies/", os.path.join(SRC, "policies") + "/")
        cfg = os.path.join(out, "sim-no-filter.yaml")
        with open(cfg, "w") as f:
            f.write(text + "\nsafety:\n  enabled: false\n")
        subprocess.run([os.path.join(BIN, "aero2-eval"), "--config", cfg, "--controller", "ppo", "--out", out,
                        "--no-figures", "--quiet"], check=True, stdout=subprocess.DEVNULL)
        with open(os.path.join(out, "ppo_profile80.csv")) as f:
            rows = list(csv.DictReader(f))
        # One row per 2-ms tick; the policy's steps are every 50th.
        self.assertEqual(len(rows), 40001)
        grid = rows[::50]
        self.assertEqual(len(grid), 801)
        csv_true = np.array([float(r["pitch_true_deg"]) for r in grid]) / DEG
        csv_measured = np.array([float(r["pitch_measured_deg"]) for r in grid]) / DEG
        diff_true = np.max(np.abs(csv_true - true))
        diff_measured = np.max(np.abs(csv_measured - measured))
        print(f"\nmax |true pitch env - aero2-eval CSV| = {diff_true:.3g} rad, measured {diff_measured:.3g} rad "
              f"over {len(grid)} steps")
        self.assertLess(diff_true, 1e-9)
        self.assertLess(diff_measured, 1e-9)
        # The run moved (a policy that did nothing would also "match"): it tracks the profile to a few degrees.
        self.assertGreater(np.max(np.abs(true)) * DEG, 35.0)
        # The same through aero2.evaluate's full-precision samples, voltages included.
        run = aero2.evaluate(cfg, "ppo", samples=True)["runs"]["profile80"]
        self.assertLess(np.max(np.abs(run["true_pitch_rad"][::50] - true)), 1e-9)
        self.assertTrue(np.array_equal(run["pitch_rad"][::50], measured))
        self.assertLess(np.max(np.abs(run["voltage"][::50][:800] - volts)), 1e-9)

    def test_float32_observations_are_the_rounded_float64_ones(self):
        e32 = aero2.PitchEnv(config=PAPER_TRAIN, seed=3)
        e64 = aero2.PitchEnv(config=PAPER_TRAIN, seed=3, dtype=np.float64)
        o32, _ = e32.reset(seed=3)
        o64, _ = e64.reset(seed=3)
        for k in range(30):
            a = [math.sin(0.3 * k)]
            o32, r32, _, _, _ = e32.step(a)
            o64, r64, _, _, _ = e64.step(a)
            self.assertEqual(o32.dtype, np.float32)
            self.assertEqual(o64.dtype, np.float64)
            self.assertTrue(np.array_equal(o32, o64.astype(np.float32)))
            self.assertEqual(r32, r64)

    def test_api_observation_reward_hold_and_episode(self):
        env = aero2.PitchEnv()  # the paper's environment on the default plant
        self.assertEqual(env.observation_terms, ("delta_rad", "pitch_step_rad", "pitch_rad"))
        self.assertEqual(env.observation_space.shape, (3,))
        self.assertEqual(env.action_space.shape, (1,))
        self.assertEqual(float(env.action_space.low[0]), -1.0)
        self.assertEqual(float(env.action_space.high[0]), 1.0)
        self.assertAlmostEqual(env.period_s, 0.1)
        self.assertEqual(env.action_scale_v, 24.0)
        with self.assertRaises(RuntimeError):
            env.step([0.0])  # before reset
        obs, info = env.reset(seed=1)
        self.assertEqual(list(obs), [0.0, 0.0, 0.0])  # from rest at 0°, reference 0°
        # Hold +1 (24 V) for one step: the plant the env steps is the Plant class, 0.1 s at 24 V.
        plant = aero2.Plant(env.plant)
        plant.reset()
        plant.advance(24.0, 0.1)
        obs, reward, terminated, truncated, info = env.step([3.0])  # clipped to +1
        self.assertEqual(info["action"], 1.0)
        self.assertEqual(info["voltage"], 24.0)
        self.assertEqual(info["true_pitch_rad"], plant.pitch_rad)
        counts = plant.encoder_counts()
        self.assertEqual(info["pitch_rad"], plant.counts_to_rad(counts))
        self.assertAlmostEqual(float(obs[2]), info["pitch_rad"], places=6)  # float32
        self.assertAlmostEqual(float(obs[1]), info["pitch_rad"], places=6)  # θ_1 − θ_0, θ_0 = 0
        self.assertAlmostEqual(float(obs[0]), info["pitch_rad"] - 0.0, places=6)  # r = 0 for the first 10 s
        self.assertEqual(reward, -abs(info["pitch_rad"]))  # −|Δ_{t+1}|
        self.assertFalse(terminated or truncated)
        # The episode: 800 steps, truncated (never terminated), then reset() continues with a fresh episode.
        n = 1
        while not truncated:
            obs, reward, terminated, truncated, info = env.step([0.0])
            self.assertFalse(terminated)
            n += 1
        self.assertEqual(n, 800)
        self.assertAlmostEqual(info["time_s"], 80.0)
        with self.assertRaises(RuntimeError):
            env.step([0.0])
        obs, info = env.reset()
        self.assertEqual(info["step"], 0)
        self.assertEqual(info["true_pitch_rad"], 0.0)

    def test_spaces_are_gymnasium_boxes_when_gymnasium_imports(self):
        # gymnasium is not a Debian package: without it the spaces are aero2.Box; with it (a stand-in module
        # recording its arguments here) gymnasium.spaces.Box with the same bounds.
        import sys
        import types
        self.assertNotIn("gymnasium", sys.modules)
        env = aero2.PitchEnv()
        self.assertIsInstance(env.observation_space, aero2.Box)
        self.assertTrue(env.action_space.contains(np.array([0.5], dtype=np.float32)))
        self.assertFalse(env.action_space.contains(np.array([1.5], dtype=np.float32)))

        class FakeBox:
            def __init__(self, low, high, shape, dtype):
                self.low, self.high, self.shape, self.dtype = low, high, shape, dtype

        gym = types.ModuleType("gymnasium")
        gym.spaces = types.SimpleNamespace(Box=FakeBox)
        sys.modules["gymnasium"] = gym
        try:
            env = aero2.PitchEnv()
        finally:
            del sys.modules["gymnasium"]
        self.assertIsInstance(env.action_space, FakeBox)
        self.assertEqual((env.action_space.low, env.action_space.high, env.action_space.shape), (-1.0, 1.0, (1,)))
        self.assertIsInstance(env.observation_space, FakeBox)
        self.assertEqual(env.observation_space.shape, (3,))
        self.assertEqual(env.observation_space.dtype, np.float32)

    def test_reset_with_a_seed_is_reproducible_with_noise_and_imbalance(self):
        # The integral config draws a per-episode imbalance: same seed, same episodes; another seed differs.
        cfg = os.path.join(SRC, "train/configs/ppo_integral.yaml")

        def trace(seed):
            env = aero2.PitchEnv(config=cfg)
            env.reset(seed=seed)
            out = []
            for _ in range(100):
                _, _, _, _, info = env.step([0.0])
                out.append(info["true_pitch_rad"])
            return out

        self.assertEqual(trace(7), trace(7))
        self.assertNotEqual(trace(7), trace(8))

    def test_plant_has_the_bench_effects(self):
        p = aero2.PlantParams()
        p.dead_zone_v = 2.0
        p.imbalance = 0.1
        p.encoder_counts_per_rev = 2880
        plant = aero2.Plant(p)
        plant.reset()
        self.assertEqual(plant.thrust_voltage(1.5), 0.0)  # inside the dead zone
        self.assertEqual(plant.thrust_voltage(30.0), 22.0)  # saturated at 24, minus the dead zone
        plant.advance(0.0, 30.0)  # the imbalance alone moves the beam: rests near asin(0.1/0.8185)
        self.assertGreater(plant.pitch_rad, 0.05)
        self.assertAlmostEqual(plant.counts_to_rad(1), 2 * math.pi / 2880)
        # Stops: full voltage for long enough hits the 62° stop and stays there.
        p2 = aero2.PlantParams()
        stop = aero2.Plant(p2)
        stop.reset()
        stop.advance(24.0, 20.0)
        self.assertLessEqual(stop.pitch_rad, p2.stop_max_rad)
        # Noise is seeded: two plants with the same seed read the same noisy counts.
        p3 = aero2.PlantParams()
        p3.noise_std_rad = 0.01
        a, b = aero2.Plant(p3), aero2.Plant(p3)
        a.reset()
        b.reset()
        ra = [a.encoder_counts() for _ in range(20)]
        self.assertEqual(ra, [b.encoder_counts() for _ in range(20)])
        self.assertGreater(len(set(ra)), 1)


if __name__ == "__main__":
    unittest.main()
