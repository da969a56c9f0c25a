"""Training the dance controller with PPO (seed §4.2.2), with checkpoints, resume and export.

`train` runs Stable-Baselines3's PPO on `DanceEnv` practice episodes with a survival
curriculum, judges every checkpoint by beat alignment on fixed practice scores, and
keeps the best; `export_policy` writes it as one small torch file that
`service.dance.controller.load_policy` reads without SB3 (docs/design/dance.md).
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from service.body.character import Character
from service.dance.controller import ControlConfig, DancePolicy, closed_loop, perform_with_policy
from service.dance.performance import beat_alignment_score, kinematic_beats
from service.learning.dance_env import DanceEnv, PracticeStage, practice_score
from service.store import atomic_path, read_json, write_json

TRAINED_BEAT_FEEDBACK = 0.5  # train-dance's and the service's beat feedback (the environment's own default is 0)


class TrainingError(RuntimeError):
    """Training that cannot start or resume; the message says what to do."""


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 50_000
    workers: int = 2
    seed: int = 0
    checkpoint_every: int = 10_000
    n_steps: int = 256  # per worker per rollout
    batch_size: int = 128
    epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.98  # the beat-timing term pays half a beat to a beat and a half after the actions that earned it
    gae_lambda: float = 0.95
    net: tuple[int, ...] = (64, 64)
    log_std_init: float = -3.0  # gSDE's exploration weights: small action noise at the start
    use_sde: bool = True  # state-dependent exploration, held for sde_sample_freq steps: a clock is led for a while
    sde_sample_freq: int = 16  # about a beat of control steps, so that a lead lasts long enough to move a beat
    promote_after: int = 20  # episodes judged for a curriculum step
    promote_share: float = 0.9
    validation_episodes: int = 4  # practice scores each checkpoint is judged on
    validation_moves: int = 0  # practice moves set aside for the judge alone; 0: it judges on the practised moves
    validation_level: int = 2
    control: ControlConfig = field(default_factory=ControlConfig)


def split_moves(moves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Practice and held-out indices of a vocabulary: every fourth move is held out."""
    idx = np.arange(len(moves))
    held = idx[idx % 4 == 3] if len(moves) >= 4 else idx[:0]
    return np.setdiff1d(idx, held), held


def set_aside(train_idx: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """`count` of the practice moves, evenly spaced, kept from PPO for the judge: (practised, judged).

    A judge on practised moves rewards an actor that fits them rather than one that dances
    moves it never practised (policies/README.md).
    """
    if count == 0:
        return train_idx, train_idx
    if not 1 <= count < len(train_idx):
        raise TrainingError(f"cannot set {count} of {len(train_idx)} practice moves aside for the judge: "
                            f"keep at least one to practise (--validation-moves 0 to {len(train_idx) - 1})")
    n = len(train_idx)
    judged = train_idx[(np.arange(count) * n) // count + n // (2 * count)]
    return np.setdiff1d(train_idx, judged), judged


def _make_env(character: Character, moves: np.ndarray, lead: float, level: int, control: ControlConfig, seed: int,
              move_leads: np.ndarray | None = None, move_tiers: np.ndarray | None = None):
    def make():
        from stable_baselines3.common.monitor import Monitor  # heavy: only training loads it

        return Monitor(DanceEnv(character, moves, lead=lead, level=level, config=control, seed=seed,
                                move_leads=move_leads, move_tiers=move_tiers),
                       info_keywords=("survived",))

    return make


def _vec_env(fns: list, ray: str | None):
    if ray:
        try:
            from service.learning.ray_vec_env import RayVecEnv
        except ImportError:
            raise TrainingError("--ray needs service/learning/ray_vec_env.py (RayVecEnv), which this checkout lacks; "
                                "train without --ray") from None
        return RayVecEnv(fns, ray=ray)
    if len(fns) == 1:
        from stable_baselines3.common.vec_env import DummyVecEnv  # heavy: only training loads it

        return DummyVecEnv(fns)
    from stable_baselines3.common.vec_env import SubprocVecEnv  # heavy: only training loads it

    return SubprocVecEnv(fns, start_method="forkserver")


def _callbacks(folder: Path, config: TrainConfig, state: dict, total: int, progress, judge):
    from stable_baselines3.common.callbacks import BaseCallback  # heavy: only training loads it

    class Curriculum(BaseCallback):
        """Raises the curriculum level once the current one is mostly survived; checkpoints; reports progress."""

        def __init__(self):
            super().__init__()
            self.level = state["level"]
            self.judged: list[bool] = []
            self.next_checkpoint = (state["steps"] // config.checkpoint_every + 1) * config.checkpoint_every

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "survived" in info:
                    self.judged.append(bool(info["survived"]))
            if len(self.judged) >= config.promote_after and self.level < config.control.max_level:
                if np.mean(self.judged[-config.promote_after:]) >= config.promote_share:
                    self.level += 1
                    self.judged.clear()
                    self.training_env.env_method("set_level", self.level)
            state["level"], state["steps"] = self.level, int(self.num_timesteps)
            if progress:
                progress(self.num_timesteps, total)
            if self.num_timesteps >= self.next_checkpoint:
                checkpoint(folder, self.model, state, judge)
                while self.next_checkpoint <= self.num_timesteps:
                    self.next_checkpoint += config.checkpoint_every
            return True

    return Curriculum()


def checkpoint(folder: Path, model, state: dict, judge) -> None:
    """Judge the model, write the checkpoint, and copy it to `best/` when it judged best so far."""
    steps = int(model.num_timesteps)
    result = judge(model)
    state.setdefault("validations", []).append({"steps": steps, **result})
    better = result["value"] > state.get("best", {}).get("value", -1.0)
    if better:
        state["best"] = {"steps": steps, **result}
    target = save_checkpoint(folder, model, state)
    if better:
        tmp = folder / ".best.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(target, tmp)
        shutil.rmtree(folder / "best", ignore_errors=True)
        os.replace(tmp, folder / "best")


def validation(character: Character, moves: np.ndarray, lead: float, config: TrainConfig,
               move_leads: np.ndarray | None = None):
    """A judge of policies: mean Beat Alignment Score (0 for a fall) on fixed practice scores."""
    scores = [practice_score(np.random.default_rng(77_000 + i), moves, config.validation_level, config.control,
                             move_leads)
              for i in range(config.validation_episodes)]

    def judge(model) -> dict:
        """`model` None judges the open-loop clock itself (no actor, no beat feedback)."""
        policy = None if model is None else policy_from_model(model, model.get_vec_normalize_env(),
                                                              {"control": asdict(config.control)})
        bas, fell, reward = [], [], []
        for score in scores:
            rewards = []
            perf = perform_with_policy(character, score, policy, lead=lead, control=config.control,
                                       performer=PracticeStage, on_step=lambda st: rewards.append(st.reward()[0]))
            danced = score.beats[score.count_beats[0, 0]:score.count_beats[-1, 1] + 1]
            bas.append(beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed)))
            fell.append(perf.fell)
            reward.append(float(np.mean(rewards)))
        value = float(np.mean([0.0 if f else b for b, f in zip(bas, fell)]))
        return {"value": value, "bas": float(np.mean(bas)), "falls": int(np.sum(fell)), "reward": float(np.mean(reward))}

    return judge


def save_checkpoint(folder: Path, model, state: dict) -> Path:
    """Model, normaliser and state in a new folder, then `latest.json` pointed at it; older ones pruned."""
    steps = int(model.num_timesteps)
    target = folder / f"checkpoint-{steps:09d}"
    tmp = folder / f".{target.name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    model.get_vec_normalize_env().save(str(tmp / "vecnormalize.pkl"))
    write_json(tmp / "state.json", {**state, "steps": steps})
    shutil.rmtree(target, ignore_errors=True)
    os.replace(tmp, target)
    write_json(folder / "latest.json", {"checkpoint": target.name, "steps": steps, "level": state["level"]})
    for old in sorted(folder.glob("checkpoint-*"))[:-2]:
        shutil.rmtree(old, ignore_errors=True)
    return target


def latest_checkpoint(folder: Path) -> tuple[Path, dict] | None:
    latest = Path(folder) / "latest.json"
    if not latest.exists():
        return None
    pointer = read_json(latest)
    ck = Path(folder) / pointer["checkpoint"]
    return ck, read_json(ck / "state.json")


def train(character: Character, moves: np.ndarray, lead: float, folder: Path, config: TrainConfig = TrainConfig(),
          resume: bool = False, vocabulary_key: str = "", ray: str | None = None,
          progress: Callable[[int, int], None] | None = None, move_leads: np.ndarray | None = None,
          move_tiers: np.ndarray | None = None) -> dict:
    """Train (or resume) a policy for `character` on the practice moves (`move_leads`: each move's
    lead beyond `lead`, as `Vocabulary.move_leads` gives them; `move_tiers`: each move's tier rank,
    for the amplitude curriculum of `dance_env.practice_pool`); returns the final state."""
    import torch  # heavy: only training loads it
    from stable_baselines3 import PPO  # heavy: only training loads it
    from stable_baselines3.common.vec_env import VecNormalize  # heavy: only training loads it

    torch.set_num_threads(1)
    folder = Path(folder)
    train_idx, held_idx = split_moves(moves)
    train_idx, judged_idx = set_aside(train_idx, config.validation_moves)
    found = latest_checkpoint(folder) if resume else None
    if resume and found is None:
        raise TrainingError(f"nothing to resume in {folder}: no checkpoint there yet (train without --resume)")
    if found is not None:
        ck, state = found
        if state["character"] != character.name or state["source_hash"] != character.source_hash:
            raise TrainingError(f"checkpoint {ck} is of another character file ({state['character']}); "
                                f"use another folder or train without --resume")
        asked = asdict(config.control)
        changed = {k: v for k, v in state.get("control", asked).items() if json.dumps(v) != json.dumps(asked.get(k))}
        if state.get("validation_moves", 0) != config.validation_moves:
            raise TrainingError(f"checkpoint {ck} set {state.get('validation_moves', 0)} practice moves aside for the "
                                f"judge; resume with --validation-moves {state.get('validation_moves', 0)}")
        if changed:
            raise TrainingError(f"checkpoint {ck} was trained with other control settings ("
                                + ", ".join(f"{k}={v}" for k, v in changed.items())
                                + "); resume with the same ones (e.g. --beat-weight) or train without --resume")
    else:
        if folder.exists() and any(folder.glob("checkpoint-*")):
            shutil.rmtree(folder)
        folder.mkdir(parents=True, exist_ok=True)
        state = {"character": character.name, "source_hash": character.source_hash, "steps": 0, "level": 0,
                 "seed": config.seed, "wall_seconds": 0.0, "vocabulary": vocabulary_key,
                 "control": asdict(config.control), "validation_moves": config.validation_moves}
    train_leads = None if move_leads is None else np.asarray(move_leads)[train_idx]
    train_tiers = None if move_tiers is None else np.asarray(move_tiers)[train_idx]
    fns = [_make_env(character, moves[train_idx], lead, state["level"], config.control, config.seed + 1000 * i,
                     train_leads, train_tiers)
           for i in range(config.workers)]
    venv = _vec_env(fns, ray)
    if found is not None:
        venv = VecNormalize.load(str(ck / "vecnormalize.pkl"), venv)
        model = PPO.load(ck / "model.zip", env=venv, device="cpu")
        model.num_timesteps = int(state["steps"])
    else:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=config.gamma)
        model = PPO("MlpPolicy", venv, n_steps=config.n_steps, batch_size=config.batch_size, n_epochs=config.epochs,
                    learning_rate=config.learning_rate, gamma=config.gamma, gae_lambda=config.gae_lambda,
                    use_sde=config.use_sde, sde_sample_freq=config.sde_sample_freq,
                    policy_kwargs={"net_arch": list(config.net), "log_std_init": config.log_std_init},
                    seed=config.seed, device="cpu", verbose=0)
    from stable_baselines3.common.logger import Logger  # heavy: only training loads it

    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default leaves an empty folder in /tmp per run
    venv.seed(config.seed + state["steps"])
    judge = validation(character, moves[judged_idx], lead, config,
                       None if move_leads is None else np.asarray(move_leads)[judged_idx])
    started = time.perf_counter()
    base_wall = float(state.get("wall_seconds", 0.0))
    try:
        if found is None:
            if closed_loop(config.control):  # step 0 is then more than the clock: judge the bare clock too
                state["clock_validation"] = judge(None)
            checkpoint(folder, model, state, judge)
        remaining = config.steps - state["steps"]
        callback = _callbacks(folder, config, state, config.steps, progress, judge)
        if remaining > 0:
            model.learn(remaining, callback=callback, reset_num_timesteps=False)
        state["steps"] = int(model.num_timesteps)
        state["wall_seconds"] = base_wall + time.perf_counter() - started
        if state["validations"][-1]["steps"] != state["steps"]:
            checkpoint(folder, model, state, judge)
        else:
            save_checkpoint(folder, model, state)
    finally:
        venv.close()
    best = PPO.load(folder / "best" / "model.zip", device="cpu")
    with open(folder / "best" / "vecnormalize.pkl", "rb") as f:
        normalizer = pickle.load(f)
    state.update(model=model, normalizer=venv, best_model=best, best_normalizer=normalizer,
                 train_moves=train_idx, held_out_moves=held_idx, judged_moves=judged_idx)
    return state


# --- the exported policy --------------------------------------------------------------------

def actor_layer_names(state_dict) -> list[str]:
    """The names of an SB3 policy's actor layers in its state dict, input layer first, the action layer last."""
    linear = sorted({k.rsplit(".", 1)[0] for k in state_dict if k.startswith("mlp_extractor.policy_net.")},
                    key=lambda k: int(k.split(".")[-1]))
    return linear + ["action_net"]


def actor_layers(model) -> list:
    """The actor's (weight, bias) tensors, input layer first, the action layer last."""
    sd = model.policy.state_dict()
    return [[sd[f"{n}.weight"].float().clone(), sd[f"{n}.bias"].float().clone()] for n in actor_layer_names(sd)]


def policy_from_model(model, normalizer, meta: dict) -> DancePolicy:
    layers = [(w.numpy().astype(np.float64), b.numpy().astype(np.float64)) for w, b in actor_layers(model)]
    return DancePolicy(layers, np.array(normalizer.obs_rms.mean), np.array(normalizer.obs_rms.var),
                       float(normalizer.clip_obs), {"control": asdict(ControlConfig()), **meta})


def export_policy(path: Path, model, normalizer, meta: dict, arrays: dict | None = None) -> Path:
    """Write the actor and normaliser of a trained model, with `meta` and any further `arrays` (stored as
    float64 tensors under their names), atomically to one small torch file. Dance and gait policies both."""
    import torch  # heavy: only training loads it

    blob = {
        "layers": actor_layers(model),
        "obs_mean": torch.tensor(normalizer.obs_rms.mean, dtype=torch.float64),
        "obs_var": torch.tensor(normalizer.obs_rms.var, dtype=torch.float64),
        "clip_obs": float(normalizer.clip_obs),
        **{name: torch.tensor(np.asarray(a), dtype=torch.float64) for name, a in (arrays or {}).items()},
        "meta": json.loads(json.dumps(meta, default=plain_value)),
    }
    with atomic_path(Path(path), suffix=".pt") as tmp:
        torch.save(blob, tmp)
    return Path(path)


def plain_value(v):
    """A NumPy array or scalar as JSON can hold it (json.dumps' default); TypeError for anything else."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    raise TypeError(f"cannot store {type(v).__name__} in a policy file")
