#!/usr/bin/env python3
"""A Stable-Baselines3 PPO policy run straight from its .zip as an external controller, with PyTorch.

    controllers:
      external:
        socket: /tmp/aero2-external.sock
        period_ms: 100                       # the period the policy was trained at
        command: [python3, examples/external/sb3_policy.py, --zip, my_model.zip]

Neither Stable-Baselines3 nor an aero2 conversion is needed: the zip's policy.pth is loaded with torch.load,
its MlpPolicy actor (mlp_extractor.policy_net.*, action_net) is evaluated deterministically (the mean
action), clipped to the zip's action space and scaled by --action-scale-v. The observation is the paper's
PPO observation built from the state aero2 sends (docs/ppo.md): [θ − r, θ − θ_prev, θ] in radians, θ_prev one
controller period earlier (0 step after a reset). For a policy with another observation, edit observe().
--log FILE writes one JSON line per period (seq, obs, action, u) for checking.

To run the policy inside the daemon instead (no Python on the RT path's side), convert it once with
scripts/aero2-import-sb3 (docs/ppo.md).
"""
import argparse
import io
import json
import os
import sys
import zipfile

try:
    import torch
except ImportError:  # pragma: no cover - the message is the point
    sys.exit("sb3_policy.py needs PyTorch (Debian: apt-get install python3-torch)")

from _client import serve  # noqa: E402  (aero2.external, or its file in a bare source tree)

ACTIVATIONS = {"Tanh": torch.tanh, "ReLU": torch.relu}


class Sb3Actor:
    """The deterministic actor of an SB3 MlpPolicy, from the zip SB3's model.save() writes."""

    def __init__(self, path):
        with zipfile.ZipFile(path) as z:
            state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu")
            data = json.loads(z.read("data"))
        kwargs = data.get("policy_kwargs", {})
        name = kwargs.get("activation_fn", "<class 'torch.nn.modules.activation.Tanh'>")
        name = name.rsplit(".", 1)[-1].rstrip("'>")
        if name not in ACTIVATIONS:
            raise SystemExit(f"{path}: activation {name} is not one this example evaluates")
        self.activation = ACTIVATIONS[name]
        hidden = sorted({int(k.split(".")[2]) for k in state if k.startswith("mlp_extractor.policy_net.")})
        self.layers = [(state[f"mlp_extractor.policy_net.{i}.weight"], state[f"mlp_extractor.policy_net.{i}.bias"])
                       for i in hidden]
        self.head = (state["action_net.weight"], state["action_net.bias"])
        space = data.get("action_space", {})
        # SB3 writes the bounds as numpy reprs ("low_repr": "-1.0", "low": "[-1.]").
        self.low = float(space.get("low_repr", space.get("low", "-1").strip("[]")))
        self.high = float(space.get("high_repr", space.get("high", "1").strip("[]")))

    @torch.no_grad()
    def __call__(self, obs):
        x = torch.tensor(obs, dtype=torch.float32)
        for w, b in self.layers:
            x = self.activation(x @ w.T + b)
        a = (x @ self.head[0].T + self.head[1])[0].item()
        return min(self.high, max(self.low, a))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zip", required=True, help="the SB3 model (.zip)")
    ap.add_argument("--socket", default=None, help="default: $AERO2_EXTERNAL_SOCKET")
    ap.add_argument("--action-scale-v", type=float, default=24.0, help="volts per unit action")
    ap.add_argument("--log", default=None, help="write seq, obs, action, u per period (JSON lines)")
    ap.add_argument("--reconnect", action="store_true", help="serve one connection after another")
    a = ap.parse_args()
    actor = Sb3Actor(a.zip)
    log = open(a.log, "a") if a.log else None
    previous = [0.0]

    def policy(s):
        step = 0.0 if s.reset else s.theta - previous[0]
        previous[0] = s.theta
        obs = [s.theta - s.r, step, s.theta]
        action = actor(obs)
        u = action * a.action_scale_v
        if log:
            log.write(json.dumps({"seq": s.seq, "obs": obs, "action": action, "u": u}) + "\n")
            log.flush()
        return u

    serve(policy, a.socket, reconnect=a.reconnect)
    return 0


if __name__ == "__main__":
    sys.exit(main())
