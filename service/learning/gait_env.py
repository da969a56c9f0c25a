"""A character's locomotion as a Gymnasium environment in its coactivation space (seed §3.2).

`GaitEnv` wraps a `service.motion.gait.GaitBody`: an action in [-1, 1]^k excites the k
selected coactivations, u = a·C(k) are the PD targets, the reward is the seed's
r = w_e·r_e + w_v·r_v and an episode ends by the seed's termination rules (the flight
rule switchable) or after `episode_seconds`. With C = identity it is the full joint
space, the baseline the benchmark compares with.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from service.body.character import Character
from service.motion.gait import GaitBody, GaitConfig


class GaitEnv(gym.Env):
    """Seeded gait episodes from a noisy rest pose; see the module docstring."""

    metadata = {"render_modes": []}

    def __init__(self, character: Character, basis: np.ndarray, gains: np.ndarray, config: GaitConfig = GaitConfig(),
                 seed: int | None = None):
        self.body = GaitBody(character, basis, gains, config)
        self.config = config
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.body.k,), dtype=np.float32)
        size = len(self.body.observation())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        if seed is not None:
            self.reset(seed=seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.body.reset(self.np_random), {}

    def step(self, action):
        b = self.body
        b.advance(action)
        r, terms = b.reward()
        b.total_reward += r
        why = b.failure()
        terminated = bool(why)
        truncated = not terminated and b.t >= self.config.episode_seconds - 1e-9
        info = {"terms": terms, "failure": why, "speed": float(b.velocity[0])}
        if terminated or truncated:
            info["survived"] = not terminated
        return b.observation(), r, terminated, truncated, info

    def close(self) -> None:
        self.body.close()
