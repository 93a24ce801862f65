"""The paper's PPO environment with a Gymnasium-style API, over the trainer's own C++ environment.

`PitchEnv` is `train::PitchEnv` — the class aero2-train steps — so the observation (quantised Δ, θ_t − θ_{t−1},
θ through the encoder), the action scaling (action units × action_scale_v volts), the 0.1-s zero-order hold,
the reward and the episode (the 80-s profile, 800 steps, ended by time limit only) are the trainer's, not a
re-implementation (docs/python.md).
"""
import numpy as np

from . import _core


class Box:
    """A stand-in for gymnasium.spaces.Box when gymnasium is not installed: low, high, shape, dtype."""

    def __init__(self, low, high, shape, dtype):
        self.shape = tuple(shape)
        self.dtype = np.dtype(dtype)
        self.low = np.full(self.shape, low, dtype=self.dtype)
        self.high = np.full(self.shape, high, dtype=self.dtype)

    def contains(self, x):
        x = np.asarray(x)
        return x.shape == self.shape and bool(np.all(x >= self.low) and np.all(x <= self.high))

    def __repr__(self):
        return f"Box({self.low}, {self.high}, {self.shape}, {self.dtype})"


def _box(low, high, shape, dtype):
    try:
        import gymnasium  # not a Debian package: optional
    except ImportError:
        return Box(low, high, shape, dtype)
    return gymnasium.spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


class PitchEnv:
    """reset(seed=…) -> (obs, info); step(action) -> (obs, reward, terminated, truncated, info).

    config: a training configuration (train/configs/*.yaml) — the environment aero2-train builds from it;
    None: the paper's environment on the default plant (train/configs/ppo_paper.yaml's values).
    dtype: float32 (what the trainer's networks see, default) or float64 (the values before that rounding,
    what the runtime ppo controller feeds its double-precision policy).

    reset(seed=s) makes the environment aero2-train's PitchEnv(options, s); reset() without a seed continues
    with the next episode of the same stream, exactly as the trainer's environment does after a time limit.
    Actions are clipped to the action bounds (the trainer clips before stepping). terminated is always False:
    an episode ends by its time limit only (truncated), and the trainer bootstraps it.
    """

    metadata = {"render_modes": []}

    def __init__(self, config=None, seed=0, dtype=np.float32):
        self._config = None if config is None else str(config)
        self._dtype = np.dtype(dtype)
        if self._dtype not in (np.float32, np.float64):
            raise ValueError("dtype must be float32 or float64")
        self._core = _core._EnvCore(self._config, int(seed))
        n = len(self._core.observation_terms.split(","))
        self.observation_terms = tuple(self._core.observation_terms.split(","))
        self.observation_space = _box(-np.inf, np.inf, (n,), self._dtype)
        self.action_space = _box(self._core.action_low, self._core.action_high, (1,), np.float32)
        self.period_s = self._core.period_s
        self.action_scale_v = self._core.action_scale_v
        self.episode_steps = self._core.episode_steps
        self.plant = self._core.plant
        self._pending = None  # the next episode's first observation, after a time limit
        self._step = None  # None until reset()

    def _obs(self, terminal=False):
        if self._dtype == np.float64:
            return self._core.terminal_f64() if terminal else self._core.obs_f64()
        return self._core.terminal() if terminal else self._core.obs()

    def _info(self):
        pitch, rate = self._core.true_state()
        return {"step": self._step, "time_s": self._step * self.period_s,
                "reference_rad": self._core.reference_at(self._step), "true_pitch_rad": pitch,
                "true_rate_rad_s": rate}

    def reset(self, seed=None, options=None):
        if options:
            raise ValueError(f"PitchEnv.reset: unknown options {sorted(options)}")
        if seed is not None:
            self._core = _core._EnvCore(self._config, int(seed))
            self._pending = None
        if self._pending is None:
            self._core.reset()
        self._pending = None
        self._step = 0
        return self._obs(), self._info()

    def step(self, action):
        if self._step is None:
            raise RuntimeError("PitchEnv.step before reset() (or after the episode's time limit)")
        a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        reward, done, info = self._core.step(a)
        self._step += 1
        info["step"] = self._step
        info["time_s"] = self._step * self.period_s
        if done:
            obs = self._obs(terminal=True)
            self._pending = self._obs()
            self._step = None
            return obs, reward, False, True, info
        return self._obs(), reward, False, False, info

    def close(self):
        pass
