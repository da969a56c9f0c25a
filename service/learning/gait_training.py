"""Training a gait with PPO in a coactivation space (seed §3.2), with checkpoints, export and resume.

`train_gait` runs Stable-Baselines3's PPO on `GaitEnv` episodes with a Gaussian policy of
fixed diagonal covariance, as the seed has it: SB3's state-independent `log_std` is set
to `log_std` and frozen (requires_grad off, so Adam never updates it), so only the mean
is learned. Every `checkpoint_every` steps the model and its observation normaliser are
saved and judged by a deterministic play of `judge_seconds`; the best-judged one is
exported by `export_gait_policy` as one small torch file that
`service.motion.gait.load_gait_policy` reads without SB3. With `gate_sparsity` the policy
gates its coactivations and training chooses among them (`learning.gait_gates`); what is
judged and exported is then the policy on the coactivations it kept.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from service.body.character import Character
from service.learning.dance_policy import actor_layer_names, actor_layers, plain_value
from service.learning.gait_env import GaitEnv
from service.motion.gait import GaitConfig, GaitPolicy, gait_measures, play_gait, target_velocity_slice
from service.store import atomic_path, read_json, write_json


class GaitTrainingError(RuntimeError):
    """Gait training that cannot start or resume; the message says what to do."""


@dataclass(frozen=True)
class GaitTrainConfig:
    steps: int = 100_000
    seed: int = 0
    checkpoint_every: int = 20_000
    n_steps: int = 1024  # steps per rollout (one environment)
    batch_size: int = 256
    epochs: int = 10
    learning_rate: float = 1e-3
    gamma: float = 0.97
    gae_lambda: float = 0.95
    net: tuple[int, ...] = (64, 64)
    log_std: float = -0.5  # the fixed log standard deviation of every excitation (σ ≈ 0.6 of the action range)
    judge_seconds: float = 10.0
    start_from: str = ""  # "NAME@SHA" of the gait policy file the actor starts from (`warm_start`); "": afresh


def _frozen_log_std(model) -> None:
    """Make the policy's Gaussian a fixed diagonal covariance: log_std gets no gradient, so Adam never moves it.

    Adam skips a parameter whose gradient is None, so the optimiser keeps its parameter
    groups as SB3 built them and saved models load back as any PPO model does.
    """
    model.policy.log_std.requires_grad_(False)


def _judge(character: Character, basis, gains, gait: GaitConfig, seconds: float):
    def judge(model, normalizer) -> dict:
        policy = policy_from_model(model, normalizer, basis, gains, {"kind": "gait", "config": asdict(gait),
                                                                     "source_hash": character.source_hash})
        footfalls = []  # a run's r_a at each step: its judge asks for feet taking turns too
        on_step = (lambda body: footfalls.append(body.alternation())) if gait.alternate else None
        m = gait_measures(play_gait(character, policy, seconds, on_step=on_step), gait)
        # surviving counts first, then the speed error as a share of the target (and a run's mean r_a)
        value = (m["seconds"] / seconds) * max(0.0, 1.0 - m["mean_abs_speed_error"] / gait.speed)
        if footfalls:
            value *= float(np.mean(footfalls))
        gated = {"gates": policy.meta["gates"], "kept": policy.meta["gate_kept"]} if "gates" in policy.meta else {}
        return {"value": float(value), "seconds": m["seconds"], "mean_speed": m["mean_speed"],
                "mean_abs_speed_error": m["mean_abs_speed_error"], "fall_reason": m["fall_reason"], **gated,
                **({"alternation": float(np.mean(footfalls))} if footfalls else {})}

    return judge


START_COUNT = 10_000  # observations the warm start's normaliser counts when its start's file says no steps

# the settings a resumed training may change: how long it runs, and so how often it is judged
RESUMABLE_CHANGES = ("steps", "checkpoint_every")


def _plain(value):
    return json.loads(json.dumps(value))


def _resume_problem(state: dict, character: Character, gait: GaitConfig, config: GaitTrainConfig,
                    gate_sparsity: float | None) -> str | None:
    """What makes a checkpoint's training another than this one ("another character file or gait"), or None."""
    if state["source_hash"] != character.source_hash or state["gait"] != _plain(asdict(gait)):
        return "another character file or gait"
    if state.get("gate_sparsity") != gate_sparsity:
        return "another gate cost (--sparsity)"
    trained = {"start_from": "", **{k: v for k, v in state.get("train", {}).items() if k not in RESUMABLE_CHANGES}}
    if trained != {k: v for k, v in _plain(asdict(config)).items() if k not in RESUMABLE_CHANGES}:
        return "other PPO settings"
    return None


def resumable_steps(folder: Path, character: Character, gait: GaitConfig, config: GaitTrainConfig,
                    gate_sparsity: float | None = None) -> int | None:
    """The steps of an unfinished training in `folder` that `train_gait(..., resume=True)` can take up, or None.

    An interrupted training (a killed `coactive walk`, a cancelled or restarted gait job) can
    be taken up when its latest checkpoint is of the same character file, gait, selection
    and PPO settings (its budget aside) and no further on than `config.steps`.
    """
    latest = Path(folder) / "latest.json"
    try:
        state = read_json(Path(folder) / read_json(latest)["checkpoint"] / "state.json")
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if _resume_problem(state, character, gait, config, gate_sparsity) or not 0 < int(state["steps"]) <= config.steps:
        return None
    return int(state["steps"])


def train_gait(character: Character, basis: np.ndarray, gains: np.ndarray, folder: Path,
               gait: GaitConfig = GaitConfig(), config: GaitTrainConfig = GaitTrainConfig(), resume: bool = False,
               progress: Callable[[int, int], None] | None = None, gate_sparsity: float | None = None,
               start: GaitPolicy | None = None) -> dict:
    """Train (or resume) a gait policy in the control space (basis C(k), gains g); returns the final state.

    The state holds the judged checkpoints and, under "best_model" and "best_normalizer", the
    best one. `gate_sparsity` λ (None: no gates) trains a `GatedPolicy` that chooses among the
    k coactivations, each open gate costing λ. `start`, with `config.start_from` naming it, is a
    gait whose actor a fresh training starts from (`warm_start`; `start_problem` says which can).
    """
    import torch  # heavy: only training loads it
    from stable_baselines3 import PPO  # heavy: only training loads it
    from stable_baselines3.common.callbacks import (
        BaseCallback,  # heavy: only training loads it
    )
    from stable_baselines3.common.logger import Logger  # heavy: only training loads it
    from stable_baselines3.common.monitor import (
        Monitor,  # heavy: only training loads it
    )
    from stable_baselines3.common.vec_env import (  # heavy: only training loads it
        DummyVecEnv,
        VecNormalize,
    )

    torch.set_num_threads(1)
    folder = Path(folder)
    latest = folder / "latest.json"
    if resume and not latest.exists():
        raise GaitTrainingError(f"nothing to resume in {folder}: no checkpoint there yet (train without --resume)")
    if (start is None) != (not config.start_from):
        raise GaitTrainingError("a warm start needs both the starting policy and its name in config.start_from")
    if start is not None and gate_sparsity is not None:
        raise GaitTrainingError("a gated training (--auto) cannot start from a gait policy: give --coactivations")
    venv = DummyVecEnv([lambda: Monitor(GaitEnv(character, basis, gains, gait, seed=config.seed),
                                        info_keywords=("survived",))])
    if resume:
        state = read_json(folder / read_json(latest)["checkpoint"] / "state.json")
        problem = _resume_problem(state, character, gait, config, gate_sparsity)
        if problem:
            raise GaitTrainingError(f"the checkpoint in {folder} is of {problem}; "
                                    f"use another folder or train without --resume")
        ck = folder / read_json(latest)["checkpoint"]
        venv = VecNormalize.load(str(ck / "vecnormalize.pkl"), venv)
        model = PPO.load(ck / "model.zip", env=venv, device="cpu")
        model.num_timesteps = int(state["steps"])
    else:
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        state = {"character": character.name, "source_hash": character.source_hash, "steps": 0,
                 "gait": asdict(gait), "train": asdict(config), "gate_sparsity": gate_sparsity,
                 "wall_seconds": 0.0, "validations": []}
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=config.gamma)
        kwargs = {"net_arch": list(config.net), "log_std_init": config.log_std}
        if gate_sparsity is None:
            policy_class = "MlpPolicy"
        else:
            from service.learning.gait_gates import GatedPolicy  # heavy (torch, SB3): only training loads it

            policy_class, kwargs = GatedPolicy, {**kwargs, "gate_sparsity": float(gate_sparsity)}
        model = PPO(policy_class, venv, n_steps=config.n_steps, batch_size=config.batch_size, n_epochs=config.epochs,
                    learning_rate=config.learning_rate, gamma=config.gamma, gae_lambda=config.gae_lambda,
                    policy_kwargs=kwargs, seed=config.seed, device="cpu", verbose=0)
        if start is not None:
            warm_start(model, venv, start, gait)
    _frozen_log_std(model)
    model.set_logger(Logger(folder=None, output_formats=[]))
    judge = _judge(character, basis, gains, gait, config.judge_seconds)
    if gate_sparsity is not None:
        from service.learning.gait_gates import GATE_WARMUP as gate_warmup  # heavy: only gated training loads it
    started, base_wall = time.perf_counter(), float(state["wall_seconds"])

    def trained_steps() -> int:
        """The steps PPO has updated the model on (one environment, every epoch run): a check from the step
        callback comes mid-rollout, before that rollout's update, so this trails the steps collected."""
        return int(model._n_updates // config.epochs * config.n_steps)

    def check() -> None:
        state["wall_seconds"] = base_wall + time.perf_counter() - started
        result = {"steps": int(model.num_timesteps), "trained_steps": trained_steps(), **judge(model, venv)}
        state["validations"].append(result)
        better = result["value"] > state.get("best", {}).get("value", -1.0)
        if better:
            state["best"] = result
        target = _save(folder, model, venv, state)
        if better:
            tmp = folder / ".best.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(target, tmp)
            shutil.rmtree(folder / "best", ignore_errors=True)
            os.replace(tmp, folder / "best")

    class Checkpoints(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next = (state["steps"] // config.checkpoint_every + 1) * config.checkpoint_every

        def _on_step(self) -> bool:
            state["steps"] = int(self.num_timesteps)
            if gate_sparsity is not None:  # the gates' warm-up (learning.gait_gates)
                model.policy.gates_learn = self.num_timesteps >= gate_warmup * config.steps
            if progress:
                progress(self.num_timesteps, config.steps)
            if self.num_timesteps >= self.next:
                check()
                while self.next <= self.num_timesteps:
                    self.next += config.checkpoint_every
            return True

    try:
        remaining = config.steps - state["steps"]
        if remaining > 0:
            model.learn(remaining, callback=Checkpoints(), reset_num_timesteps=False)
        state["steps"] = int(model.num_timesteps)
        # a check that fell on the last rollout's last step judged the model before its update: judge the final one
        last = state["validations"][-1] if state["validations"] else None
        if last is None or last["steps"] != state["steps"] or last.get("trained_steps", trained_steps()) != trained_steps():
            check()
    finally:
        venv.close()
    best = PPO.load(folder / "best" / "model.zip", device="cpu")
    with open(folder / "best" / "vecnormalize.pkl", "rb") as f:
        normalizer = pickle.load(f)
    state["best_model"], state["best_normalizer"] = best, normalizer
    return state


def start_problem(start: GaitPolicy, character: Character, basis: np.ndarray, gains: np.ndarray,
                  gait: GaitConfig, net: tuple[int, ...]) -> str | None:
    """Why a training of this character, control space and gait cannot start from `start`, or None."""
    if start.meta.get("source_hash") != character.source_hash:
        return f"it was trained on another character file ({start.meta.get('character')})"
    k0, basis = start.basis.shape[0], np.asarray(basis)
    if start.basis.shape[1] != basis.shape[1] or k0 > basis.shape[0] \
            or not np.allclose(start.basis, basis[:k0], atol=1e-9) or not np.allclose(start.gains, gains[:k0], atol=1e-9):
        return ("its control space is another one (give the coactivations it was trained on, "
                "then any it should gain)")
    if (start.config.clock_hz > 0) != (gait.clock_hz > 0):
        return "one of the two gaits has a clock in its observation and the other has none"
    hidden = tuple(int(w.shape[0]) for w, _ in start.layers[:-1])
    if hidden != tuple(net):
        return f"its actor's layers are {list(hidden)}, this training's {list(net)}"
    return None


def warm_start(model, venv, start: GaitPolicy, gait: GaitConfig) -> None:
    """Start a fresh PPO model's actor and observation normaliser from another gait's (a speed curriculum).

    The critic starts afresh. The normaliser's statistics of the target velocity are scaled by
    the ratio of the two targets, so that the starting actor sees the new target as it saw its
    own and first moves as that gait did; the reward then asks for the new speed. The
    normaliser counts the start's training steps, so that its statistics change slowly.
    A control space that extends the start's (its rows first, then new ones) starts the new
    coactivations' excitations at 0 and their last actions unseen (zero weights), so the
    start's gait is where training begins and exploration adds the new ones.
    """
    import torch  # heavy: only training loads it

    gained = model.action_space.shape[0] - start.basis.shape[0]
    layers = [[np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)] for w, b in start.layers]
    layers[0][0] = np.hstack([layers[0][0], np.zeros((layers[0][0].shape[0], gained))])  # the last action's new entries
    layers[-1] = [np.vstack([layers[-1][0], np.zeros((gained, layers[-1][0].shape[1]))]), np.r_[layers[-1][1], np.zeros(gained)]]
    sd = model.policy.state_dict()
    names = actor_layer_names(sd)
    if len(names) != len(layers):
        raise GaitTrainingError(f"the starting actor has {len(layers)} layers, this one {len(names)}")
    for name, (w, b) in zip(names, layers):
        sd[f"{name}.weight"] = torch.as_tensor(w, dtype=sd[f"{name}.weight"].dtype)
        sd[f"{name}.bias"] = torch.as_tensor(b, dtype=sd[f"{name}.bias"].dtype)
    model.policy.load_state_dict(sd)
    rms = venv.obs_rms
    mean = np.r_[np.array(start.obs_mean, dtype=np.float64), np.zeros(gained)]
    var = np.r_[np.array(start.obs_var, dtype=np.float64), np.ones(gained)]
    if mean.shape != rms.mean.shape:
        raise GaitTrainingError(f"the starting gait observes {mean.size} numbers, this one {rms.mean.size}")
    target = target_velocity_slice(gait, mean.size, model.action_space.shape[0])
    ratio = np.array([gait.speed / start.config.speed, 1.0])
    mean[target], var[target] = mean[target] * ratio, var[target] * ratio**2
    rms.mean, rms.var, rms.count = mean, var, float(start.meta.get("steps", START_COUNT))


def _save(folder: Path, model, venv, state: dict) -> Path:
    steps = int(model.num_timesteps)
    target = folder / f"checkpoint-{steps:09d}"
    tmp = folder / f".{target.name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    venv.save(str(tmp / "vecnormalize.pkl"))
    write_json(tmp / "state.json", {k: v for k, v in state.items() if not k.startswith("best_")} | {"steps": steps})
    shutil.rmtree(target, ignore_errors=True)
    os.replace(tmp, target)
    write_json(folder / "latest.json", {"checkpoint": target.name, "steps": steps})
    for old in sorted(folder.glob("checkpoint-*"))[:-2]:
        shutil.rmtree(old, ignore_errors=True)
    return target


def policy_from_model(model, normalizer, basis, gains, meta: dict) -> GaitPolicy:
    """The run-time `GaitPolicy` of an SB3 model and its VecNormalize.

    A gated model's policy is pruned to the coactivations it kept (`gait_gates.prune`); its
    meta then says which ("gate_kept", 0-based rows of `basis`) and the gates.
    """
    layers = [(w.numpy().astype(np.float64), b.numpy().astype(np.float64)) for w, b in actor_layers(model)]
    policy = GaitPolicy(layers, np.array(normalizer.obs_rms.mean), np.array(normalizer.obs_rms.var),
                        float(normalizer.clip_obs), np.asarray(basis, dtype=float), np.asarray(gains, dtype=float),
                        dict(meta))
    if not hasattr(model.policy, "gate_logits"):
        return policy
    from service.learning.gait_gates import kept, prune  # heavy (torch, SB3): only gated models load it

    gates = model.policy.gates()
    return prune(policy, gates, kept(gates))


def write_gait_policy(path: Path, policy: GaitPolicy) -> Path:
    """Write a `GaitPolicy` (actor, normaliser, control space C(k), gains and meta) atomically to one torch file."""
    import torch  # heavy: only training loads it

    def tensor(a):
        return torch.tensor(np.asarray(a, dtype=np.float64), dtype=torch.float64)

    blob = {"layers": [[tensor(w), tensor(b)] for w, b in policy.layers], "obs_mean": tensor(policy.obs_mean),
            "obs_var": tensor(policy.obs_var), "clip_obs": float(policy.clip_obs), "basis": tensor(policy.basis),
            "gains": tensor(policy.gains), "meta": json.loads(json.dumps({"kind": "gait", **policy.meta},
                                                                         default=plain_value))}
    with atomic_path(Path(path), suffix=".pt") as tmp:
        torch.save(blob, tmp)
    return Path(path)


def export_gait_policy(path: Path, model, normalizer, basis, gains, meta: dict) -> Path:
    """Write a trained model's gait policy (`policy_from_model`), with `meta`, atomically to one torch file."""
    return write_gait_policy(path, policy_from_model(model, normalizer, basis, gains, meta))
