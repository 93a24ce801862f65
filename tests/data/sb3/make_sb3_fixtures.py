#!/usr/bin/env python3
"""Writes Stable-Baselines3-layout PPO model zips with real PyTorch, and the actions torch computes for them.

    /usr/bin/python3 tests/data/sb3/make_sb3_fixtures.py tests/data/sb3

Needs Debian's python3-torch (apt-get install python3-torch; only for regenerating these fixtures — the
converter and the tests do not use torch). Stable-Baselines3 itself is not a Debian package, so its layout
is rebuilt here from its sources (stable_baselines3/common/policies.py ActorCriticPolicy,
common/torch_layers.py MlpExtractor, common/save_util.py save_to_zip_file / data_to_json):

  - policy.pth = torch.save(policy.state_dict()) of a module with SB3's attribute names: log_std (a
    Parameter), mlp_extractor.policy_net / value_net (nn.Sequential of Linear and the activation, so the
    Linear layers are .0, .2, .4 …), action_net, value_net;
  - data = the JSON SB3 writes: JSON-able attributes as they are, other objects as {":type:", ":serialized:"
    (base64 pickle), readable first-level fields}. The class objects are pickled by reference under
    SB3's/gymnasium's module names (placeholder modules registered here), as cloudpickle pickles importable
    classes; the converter never unpickles these blobs.

Fixtures (small on purpose): tanh 64-64, ReLU 64-64, tanh 32-32-32 with log_std_init −0.7; sac_policy.zip
(SAC's state dict and policy class: refused by class name); unknown_keys.zip (a PPO state dict plus
mlp_extractor.shared_net.0.*: refused by key name). actions.json holds, for the convertible ones, 40
observations and torch's float32 forward pass: mean action and the deterministic action clip(mean, −1, 1).
"""
import base64
import io
import json
import pickle
import sys
import types
import zipfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

OBS = 3
SB3_VERSION = "2.1.0"


def placeholder_class(module, name, doc=""):
    """A class importable as module.name, so pickle stores it by reference (as cloudpickle does)."""
    parts = module.split(".")
    for i in range(1, len(parts) + 1):
        sys.modules.setdefault(".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
    cls = type(name, (), {"__module__": module, "__doc__": doc})
    setattr(sys.modules[module], name, cls)
    return cls


ActorCriticPolicy = placeholder_class("stable_baselines3.common.policies", "ActorCriticPolicy",
                                      "\n    Policy class for actor-critic algorithms (has both policy and value "
                                      "prediction).\n    Used by A2C, PPO and the likes.\n")
SACPolicy = placeholder_class("stable_baselines3.sac.policies", "SACPolicy", "\n    Policy class (with both actor "
                              "and critic) for SAC.\n")
GymBox = placeholder_class("gymnasium.spaces.box", "Box")


def serialized(obj, readable):
    """SB3's data_to_json entry for a value JSON cannot hold."""
    entry = {":type:": str(type(obj)), ":serialized:": base64.b64encode(pickle.dumps(obj, protocol=5)).decode()}
    entry.update(readable)
    return entry


def box_entry(shape, low, high):
    box = GymBox()
    box.__dict__.update({"dtype": "float32", "_shape": tuple(shape)})
    lo = np.full(shape, low, dtype=np.float32)
    hi = np.full(shape, high, dtype=np.float32)
    return serialized(box, {"dtype": "float32", "bounded_below": str(np.isfinite(lo)),
                            "bounded_above": str(np.isfinite(hi)), "_shape": list(shape), "low": str(lo),
                            "high": str(hi), "low_repr": repr(float(low)), "high_repr": repr(float(high)),
                            "_np_random": None})


class MlpExtractor(nn.Module):
    def __init__(self, n_in, pi, vf, act):
        super().__init__()

        def mlp(widths):
            layers, last = [], n_in
            for w in widths:
                layers += [nn.Linear(last, w), act()]
                last = w
            return nn.Sequential(*layers), last

        self.policy_net, self.latent_pi = mlp(pi)
        self.value_net, self.latent_vf = mlp(vf)


class PpoMlpPolicy(nn.Module):
    """ActorCriticPolicy's parameters for a flat Box observation and a 1-D Box action."""

    def __init__(self, pi, vf, act, log_std_init):
        super().__init__()
        self.mlp_extractor = MlpExtractor(OBS, pi, vf, act)
        self.action_net = nn.Linear(self.mlp_extractor.latent_pi, 1)
        self.value_net = nn.Linear(self.mlp_extractor.latent_vf, 1)
        self.log_std = nn.Parameter(torch.ones(1) * log_std_init)

    def mean_action(self, obs):
        return self.action_net(self.mlp_extractor.policy_net(obs))


class SacPolicyParams(nn.Module):
    """SAC's MlpPolicy state-dict names (actor.latent_pi, actor.mu, actor.log_std, critic.qf0 …)."""

    def __init__(self):
        super().__init__()
        self.actor = nn.Module()
        self.actor.latent_pi = nn.Sequential(nn.Linear(OBS, 16), nn.ReLU(), nn.Linear(16, 16), nn.ReLU())
        self.actor.mu = nn.Linear(16, 1)
        self.actor.log_std = nn.Linear(16, 1)
        self.critic = nn.Module()
        self.critic.qf0 = nn.Sequential(nn.Linear(OBS + 1, 16), nn.ReLU(), nn.Linear(16, 1))


def torch_bytes(obj):
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def data_json(policy_class, policy_kwargs):
    if policy_kwargs:
        kwargs = serialized(policy_kwargs, {k: (v if isinstance(v, (list, dict, int, float)) else str(v))
                                            for k, v in policy_kwargs.items()})
    else:
        kwargs = {}
    data = {
        "policy_class": serialized(policy_class, {"__module__": policy_class.__module__,
                                                  "__doc__": policy_class.__doc__}),
        "verbose": 0,
        "policy_kwargs": kwargs,
        "num_timesteps": 0,
        "_total_timesteps": 0,
        "_num_timesteps_at_start": 0,
        "seed": None,
        "action_noise": None,
        "learning_rate": 0.0003,
        "tensorboard_log": None,
        "_last_original_obs": None,
        "_episode_num": 0,
        "use_sde": False,
        "sde_sample_freq": -1,
        "_current_progress_remaining": 1.0,
        "_stats_window_size": 100,
        "ep_info_buffer": None,
        "ep_success_buffer": None,
        "_n_updates": 0,
        "observation_space": box_entry([OBS], -np.inf, np.inf),
        "action_space": box_entry([1], -1.0, 1.0),
        "n_envs": 1,
        "n_steps": 2048,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "batch_size": 64,
        "n_epochs": 10,
        "normalize_advantage": True,
        "target_kl": None,
    }
    return json.dumps(data, indent=4)


def write_zip(path, data, state_dict):
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("data", data)
        z.writestr("pytorch_variables.pth", torch_bytes({}))
        z.writestr("policy.pth", torch_bytes(state_dict))
        z.writestr("_stable_baselines3_version", SB3_VERSION)
        z.writestr("system_info.txt", f"- Stable-Baselines3: {SB3_VERSION} (layout written by make_sb3_fixtures.py)\n"
                                      f"- PyTorch: {torch.__version__}\n")


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    torch.manual_seed(14)
    gen = np.random.default_rng(14)
    # Observations in the paper's ranges: Δ within ±80°, a pitch step within ±3°, θ within ±45° (radians),
    # plus the origin.
    obs = np.concatenate([np.zeros((1, OBS)), gen.uniform([-1.4, -0.05, -0.8], [1.4, 0.05, 0.8], (39, OBS))])
    obs = obs.astype(np.float32)
    expected = {"generator": "tests/data/sb3/make_sb3_fixtures.py", "torch": torch.__version__,
                "observations": obs.astype(np.float64).tolist(), "policies": {}}
    cases = [
        ("tanh_64_64", [64, 64], nn.Tanh, 0.0, {}),  # SB3's defaults: policy_kwargs empty
        ("relu_64_64", [64, 64], nn.ReLU, 0.0, {"activation_fn": nn.ReLU, "net_arch": {"pi": [64, 64],
                                                                                      "vf": [64, 64]}}),
        ("tanh_32_32_32_log_std", [32, 32, 32], nn.Tanh, -0.7, {"net_arch": [32, 32, 32], "log_std_init": -0.7,
                                                               "activation_fn": nn.Tanh}),
    ]
    for name, arch, act, log_std_init, kwargs in cases:
        policy = PpoMlpPolicy(arch, arch, act, log_std_init)
        with torch.no_grad():
            policy.action_net.weight.mul_(8.0)  # so that some actions clip (SB3's 0.01 init would not)
        write_zip(out / f"{name}.zip", data_json(ActorCriticPolicy, kwargs), policy.state_dict())
        with torch.no_grad():
            mean = policy.mean_action(torch.from_numpy(obs))[:, 0].numpy().astype(np.float64)
        expected["policies"][name] = {"activation": "relu" if act is nn.ReLU else "tanh", "net_arch": arch,
                                      "log_std": float(policy.log_std.item()), "mean_action": mean.tolist(),
                                      "action": np.clip(mean, -1.0, 1.0).tolist()}
        print(f"{name}: {int((np.abs(mean) > 1).sum())} of {len(mean)} actions clipped")
    write_zip(out / "sac_policy.zip", data_json(SACPolicy, {"net_arch": [16, 16], "activation_fn": nn.ReLU}),
              SacPolicyParams().state_dict())
    extra = PpoMlpPolicy([64, 64], [64, 64], nn.Tanh, 0.0).state_dict()
    extra["mlp_extractor.shared_net.0.weight"] = torch.zeros(8, OBS)
    extra["mlp_extractor.shared_net.0.bias"] = torch.zeros(8)
    write_zip(out / "unknown_keys.zip", data_json(ActorCriticPolicy, {}), extra)
    (out / "actions.json").write_text(json.dumps(expected, indent=1) + "\n")


if __name__ == "__main__":
    main()
