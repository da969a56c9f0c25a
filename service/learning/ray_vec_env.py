"""An SB3 vectorised environment whose sub-environments live in Ray actors.

`RayVecEnv` behaves like Stable-Baselines3's SubprocVecEnv (auto-reset with the
terminal observation in the info, seeds and options used once, env_method, get_attr,
set_attr) so PPO can step the dance environment on a Ray cluster as it does on local
worker processes. Each sub-environment is made by its factory inside its own actor; the
factories must be picklable and importable on the cluster's workers (see
service/executor.py for what a remote cluster needs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn
from stable_baselines3.common.vec_env.patch_gym import _patch_env
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs

from service.executor import ExecutorError, connect_ray


class EnvActor:
    """One sub-environment, stepped as SubprocVecEnv's worker steps it."""
    def __init__(self, factory: Callable[[], gym.Env]):
        self.env = _patch_env(factory())

    def spaces(self):
        return self.env.observation_space, self.env.action_space

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        done = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        reset_info = {}
        if done:
            info["terminal_observation"] = observation
            observation, reset_info = self.env.reset()
        return observation, reward, done, info, reset_info

    def reset(self, seed, options):
        return self.env.reset(seed=seed, **({"options": options} if options else {}))

    def render(self):
        return self.env.render()

    def env_method(self, name: str, args, kwargs):
        return self.env.get_wrapper_attr(name)(*args, **kwargs)

    def get_attr(self, name: str):
        return self.env.get_wrapper_attr(name)

    def has_attr(self, name: str) -> bool:
        try:
            self.env.get_wrapper_attr(name)
            return True
        except AttributeError:
            return False

    def set_attr(self, name: str, value) -> None:
        setattr(self.env, name, value)

    def is_wrapped(self, wrapper_class) -> bool:
        return is_wrapped(self.env, wrapper_class)

    def close(self) -> None:
        self.env.close()


class RayVecEnv(VecEnv):
    """len(env_fns) environments, each in a Ray actor holding `cpus_per_env` CPUs.

    `ray` is as for RayExecutor: `local`, `auto` or an address; a running Ray session is
    reused, and left running by close() (Ray ends a local one when this process exits).
    The actors must all be placed within `start_timeout` seconds, else the cluster lacks
    the CPUs and the error says so.
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], ray: str = "local", cpus_per_env: float = 1.0,
                 start_timeout: float = 120.0):
        if not env_fns:
            raise ValueError("RayVecEnv needs at least one environment factory")
        self._ray = connect_ray(ray, workers=max(1, int(np.ceil(len(env_fns) * cpus_per_env))))
        actor = self._ray.remote(num_cpus=cpus_per_env, max_restarts=0)(EnvActor)
        self.actors = [actor.remote(fn) for fn in env_fns]
        self.waiting, self.closed, self._pending = False, False, []
        try:
            spaces = self._ray.get([a.spaces.remote() for a in self.actors], timeout=start_timeout)
        except self._ray.exceptions.GetTimeoutError:
            cpus = self._ray.cluster_resources().get("CPU", 0)
            self._kill()
            raise ExecutorError(f"{len(env_fns)} environments of {cpus_per_env} CPU each did not start within "
                                f"{start_timeout:.0f} s on a Ray cluster of {cpus:g} CPUs; use fewer environments "
                                f"or a smaller cpus_per_env") from None
        super().__init__(len(env_fns), *spaces[0])

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = [a.step.remote(action) for a, action in zip(self.actors, actions, strict=True)]
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        results = self._ray.get(self._pending)
        self.waiting, self._pending = False, []
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
        return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), infos

    def reset(self) -> VecEnvObs:
        results = self._ray.get([a.reset.remote(self._seeds[i], self._options[i]) for i, a in enumerate(self.actors)])
        obs, self.reset_infos = zip(*results, strict=True)
        self._reset_seeds()
        self._reset_options()
        return _stack_obs(obs, self.observation_space)

    def _targets(self, indices: VecEnvIndices) -> list:
        return [self.actors[i] for i in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None for _ in self.actors]
        return self._ray.get([a.render.remote() for a in self.actors])

    def has_attr(self, attr_name: str) -> bool:
        return all(self._ray.get([a.has_attr.remote(attr_name) for a in self.actors]))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._ray.get([a.get_attr.remote(attr_name) for a in self._targets(indices)])

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._ray.get([a.set_attr.remote(attr_name, value) for a in self._targets(indices)])

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._ray.get([a.env_method.remote(method_name, method_args, method_kwargs)
                              for a in self._targets(indices)])

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._ray.get([a.is_wrapped.remote(wrapper_class) for a in self._targets(indices)])

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            self._ray.get(self._pending)
        self._ray.get([a.close.remote() for a in self.actors])
        self._kill()
        self.closed = True

    def _kill(self) -> None:
        for a in self.actors:
            self._ray.kill(a)
