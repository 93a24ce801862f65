"""aero2 from Python: the simulated plant, the paper's PPO environment, policies and the evaluation protocol.

    import aero2
    env = aero2.PitchEnv()                              # the paper's PPO environment (docs/python.md)
    policy = aero2.Policy("policies/ppo_paper.safetensors")
    summary = aero2.evaluate("configs/sim.yaml", "ppo")  # summary.json's numbers for one controller

Everything runs the product's C++ code (aero2._core): the same plant, environment, policy loader and
evaluation as aero2-train, aero2-eval and aero2d.
"""
import json

from . import _core
from ._core import ConfigError, ControlInput, Plant, PlantParams, PitchModel, Policy, PolicyError
from ._core import SafetensorsError, plant_params_from_config
from .env import Box, PitchEnv

__all__ = ["Box", "ConfigError", "ControlInput", "PitchEnv", "PitchModel", "Plant", "PlantParams", "Policy",
           "PolicyError", "SafetensorsError", "controller_names", "evaluate", "plant_params_from_config"]


def controller_names():
    """The controllers this build can make by name (those a configuration file configures: lqi, mpc, …)."""
    return list(_core._controller_names())


def evaluate(config_path, controller, period_s=None, name=None, samples=False, threads=0, profiles=None):
    """Runs the paper's protocol (80-s profile, eight steps) on the simulated plant under the virtual clock.

    controller: a configured controller's name ("lqi", "mpc", "ppo", …), or a Python callable
    `u = controller(inp)` (inp: aero2.ControlInput; volts out) run every `period_s` seconds (a whole multiple
    of the configuration's loop.base_period_ms); if it has a `reset(inp)` method, that is called at the start
    of each of the nine runs.

    Returns the controller's entry of aero2-eval's summary.json as a dict (profile.mean_abs_error_deg, steps,
    mean_abs_steady_state_error_deg, mean_overshoot_pct, mean_rise_time_s, compute_time_us, fallbacks,
    faulted, …). samples=True adds "runs": {"profile80": {...}, "step_+5": {...}, …}, each a dict of numpy
    arrays (t_s, reference_rad, pitch_rad, true_pitch_rad, voltage, controller_ran) at every base tick —
    aero2-eval's CSV columns at full precision.

    profiles: a list of reference profiles to run instead of the protocol — profile files (.yaml segments,
    .csv t_s,r_deg; docs/evaluation.md) or built-in names (paper_80s, step_20, …). Then the result is
    {profile name: that profile's entry of aero2-eval --profile's profiles.json for this controller}
    (mean_abs_error_deg, limit_ratio, and for step profiles steps, max_overshoot_pct, …), each with
    "limit_mean_abs_error_deg"; samples=True adds its "run" arrays.
    """
    config_path = str(config_path)
    if profiles is not None:
        return _evaluate_profiles(config_path, controller, period_s, name, samples, threads, profiles)
    if isinstance(controller, str):
        if period_s is not None:
            raise ValueError("period_s is for a Python controller; a configured one has its own period")
        text, runs = _core._evaluate_named(config_path, [controller], int(threads))
        key = controller
    elif callable(controller):
        if period_s is None:
            raise ValueError("a Python controller needs period_s (seconds per update)")
        key = name or getattr(controller, "__name__", None) or type(controller).__name__
        text, runs = _core._evaluate_python(config_path, key, controller, float(period_s))
    else:
        raise TypeError("controller must be a configured controller's name or a callable")
    result = json.loads(text)["controllers"][key]
    if samples:
        result["runs"] = runs[key]
    return result


def _evaluate_profiles(config_path, controller, period_s, name, samples, threads, profiles):
    if isinstance(profiles, (str, bytes)):
        raise TypeError("profiles must be a list of files or names")
    profiles = [str(p) for p in profiles]
    if not profiles:
        raise ValueError("profiles: name at least one profile")
    if isinstance(controller, str):
        if period_s is not None:
            raise ValueError("period_s is for a Python controller; a configured one has its own period")
        text, runs = _core._evaluate_profiles_named(config_path, [controller], profiles, int(threads))
        key = controller
    elif callable(controller):
        if period_s is None:
            raise ValueError("a Python controller needs period_s (seconds per update)")
        key = name or getattr(controller, "__name__", None) or type(controller).__name__
        text, runs = _core._evaluate_profiles_python(config_path, key, controller, float(period_s), profiles)
    else:
        raise TypeError("controller must be a configured controller's name or a callable")
    out = {}
    for p in json.loads(text)["profiles"]:
        entry = dict(p["controllers"][key])
        entry["limit_mean_abs_error_deg"] = p["limit_mean_abs_error_deg"]
        entry["duration_s"] = p["duration_s"]
        if samples:
            entry["run"] = runs[p["name"]][key]
        out[p["name"]] = entry
    return out
