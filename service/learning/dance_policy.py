"""Training the dance controller with PPO, checkpointing it, and dancing a Score with it.

PPO is Stable-Baselines3's (clipped surrogate, GAE advantages, the value function fit
to the λ-returns, i.e. TD(λ)), over `SubprocVecEnv` worker processes (or the project's
`RayVecEnv` when asked), with observations normalised by `VecNormalize`. The curriculum
moves up a level when 90% of the last 20 practice episodes at the current level
survived. Every `checkpoint_every` steps the model, the normaliser, the level and the
step count are written into a fresh checkpoint folder and then `latest.json` is
replaced atomically, so an interrupted run resumes from its last checkpoint.

Each checkpoint, and the untrained model at step 0 (which is the open-loop clock up
to the actor's near-zero initial output), is judged on a few fixed practice scores of
the practised moves (not the held-out ones): the Beat Alignment Score of the performed
motion, counted 0 for a fall. The best one is kept in `best/` and exported, so a
short run never ships a policy that validated worse than where it started.

A finished policy is exported as one small torch file: the actor's weights, the
observation normaliser, the moves it practised and held out, the vocabulary key and
the control settings; `perform_with_policy` needs neither SB3 nor the checkpoint.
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

import policies as _committed

from service.body.character import Character
from service.learning.dance_env import ControlConfig, DanceEnv, Stage, closed_loop, open_loop
from service.body.physics import rotate
from service.dance.performance import Performance, Score
from service.store import atomic_path, read_json, write_json

POLICIES = Path(_committed.__file__).resolve().parent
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
    log_std_init: float = -3.0  # gSDE's exploration weights: action noise std 0.25 of the bound at the start (measured)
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

    A judge on practised moves rewards an actor that fits them: the kangaroo's, chosen so,
    cost 0.009 ± 0.004 BAS on the moves it never practised (policies/README.md).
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
              move_leads: np.ndarray | None = None):
    def make():
        from stable_baselines3.common.monitor import Monitor

        return Monitor(DanceEnv(character, moves, lead=lead, level=level, config=control, seed=seed,
                                move_leads=move_leads),
                       info_keywords=("survived",))

    return make


def _vec_env(fns: list, ray: str | None):
    if ray:
        try:
            from service.learning.ray_vec_env import RayVecEnv
        except ImportError:
            raise TrainingError("--ray needs service/ray_vec_env.py (RayVecEnv), which this checkout lacks; "
                                "train without --ray") from None
        return RayVecEnv(fns, ray=ray)
    if len(fns) == 1:
        from stable_baselines3.common.vec_env import DummyVecEnv

        return DummyVecEnv(fns)
    from stable_baselines3.common.vec_env import SubprocVecEnv

    return SubprocVecEnv(fns, start_method="forkserver")


def _callbacks(folder: Path, config: TrainConfig, state: dict, total: int, progress, judge):
    from stable_baselines3.common.callbacks import BaseCallback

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
    from service.learning.dance_env import practice_score
    from service.dance.performance import beat_alignment_score, kinematic_beats

    scores = [practice_score(np.random.default_rng(77_000 + i), moves, config.validation_level, config.control,
                             move_leads)
              for i in range(config.validation_episodes)]

    def judge(model) -> dict:
        """`model` None judges the open-loop clock itself (no actor, no beat feedback)."""
        policy = None if model is None else policy_from_model(model, model.get_vec_normalize_env(),
                                                              {"control": asdict(config.control)})
        bas, fell, reward = [], [], []
        for score in scores:
            log = []
            perf = perform_with_policy(character, score, policy, lead=lead, log=log, control=config.control)
            danced = score.beats[score.count_beats[0, 0]:score.count_beats[-1, 1] + 1]
            bas.append(beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed)))
            fell.append(perf.fell)
            reward.append(float(np.mean([r for _, r, _ in log])))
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
          progress: Callable[[int, int], None] | None = None, move_leads: np.ndarray | None = None) -> dict:
    """Train (or resume) a policy for `character` on the practice moves (`move_leads`: each move's
    lead beyond `lead`, as `Vocabulary.move_leads` gives them); returns the final state."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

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
    fns = [_make_env(character, moves[train_idx], lead, state["level"], config.control, config.seed + 1000 * i,
                     train_leads)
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
    from stable_baselines3.common.logger import Logger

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

@dataclass
class DancePolicy:
    """A trained actor: normalised observation in, deterministic phase-progression action out."""

    layers: list  # [(weight, bias)] of the tanh MLP, the last one linear
    obs_mean: np.ndarray
    obs_var: np.ndarray
    clip_obs: float
    meta: dict

    def __post_init__(self):
        self._obs_std = np.sqrt(self.obs_var + 1e-8)

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.clip((obs - self.obs_mean) / self._obs_std, -self.clip_obs, self.clip_obs)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if i + 1 < len(self.layers):
                x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    @property
    def control(self) -> ControlConfig:
        c = dict(self.meta["control"])
        c["tempo_range"] = tuple(c["tempo_range"])
        return ControlConfig(**c)

    @property
    def moves(self) -> np.ndarray:
        return np.array(self.meta["moves"], dtype=float)


def _actor(model) -> list:
    """The actor's (weight, bias) tensors, input layer first, the action layer last."""
    sd = model.policy.state_dict()
    linear = sorted({k.rsplit(".", 1)[0] for k in sd if k.startswith("mlp_extractor.policy_net.")},
                    key=lambda k: int(k.split(".")[-1]))
    return [[sd[f"{n}.weight"].float().clone(), sd[f"{n}.bias"].float().clone()] for n in linear + ["action_net"]]


def policy_from_model(model, normalizer, meta: dict) -> DancePolicy:
    layers = [(w.numpy().astype(np.float64), b.numpy().astype(np.float64)) for w, b in _actor(model)]
    return DancePolicy(layers, np.array(normalizer.obs_rms.mean), np.array(normalizer.obs_rms.var),
                       float(normalizer.clip_obs), {"control": asdict(ControlConfig()), **meta})


def export_policy(path: Path, model, normalizer, meta: dict) -> Path:
    """Write the actor and normaliser of a trained model, with `meta`, atomically to one small torch file."""
    import torch

    blob = {
        "layers": _actor(model),
        "obs_mean": torch.tensor(normalizer.obs_rms.mean, dtype=torch.float64),
        "obs_var": torch.tensor(normalizer.obs_rms.var, dtype=torch.float64),
        "clip_obs": float(normalizer.clip_obs),
        "meta": json.loads(json.dumps(meta, default=_plain)),
    }
    with atomic_path(Path(path), suffix=".pt") as tmp:
        torch.save(blob, tmp)
    return Path(path)


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    raise TypeError(f"cannot store {type(v).__name__} in a policy file")


def load_policy(path: str | os.PathLike) -> DancePolicy:
    import torch

    path = Path(path)
    if not path.is_file():
        raise TrainingError(f"no dance policy at {path}; train one with `coactive train-dance`")
    try:
        blob = torch.load(path, weights_only=True)
        layers = [(w.numpy().astype(np.float64), b.numpy().astype(np.float64)) for w, b in blob["layers"]]
        return DancePolicy(layers, blob["obs_mean"].numpy(), blob["obs_var"].numpy(), float(blob["clip_obs"]),
                           blob["meta"])
    except (KeyError, RuntimeError, ValueError, TypeError, EOFError, pickle.UnpicklingError) as e:
        raise TrainingError(f"{path} is not a dance policy file ({e}); retrain it with `coactive train-dance`") from None


def committed_policy(character: Character) -> Path | None:
    """The policy committed for a built-in character, if there is one for this very character file."""
    path = POLICIES / f"{character.name}.pt"
    if not path.is_file():
        return None
    try:
        meta = load_policy(path).meta
    except TrainingError:
        return None
    return path if meta.get("source_hash") == character.source_hash else None


CONTROLLERS = ("auto", "policy", "clock")


MIN_GAIN = 0.01  # validation BAS a committed policy must gain over the clock before `auto` dances with it


def training_gain(meta: dict) -> float:
    """Validation score of the exported checkpoint minus the open-loop clock's: step 0's, unless the policy's
    beat feedback made step 0 more than the clock and the clock was judged on its own (`clock_validation`)."""
    judged = {int(v["steps"]): float(v["value"]) for v in meta.get("validation", [])}
    exported = int(meta.get("exported_steps", 0))
    clock = meta.get("clock_validation")
    if clock is not None and exported in judged:
        return judged[exported] - float(clock["value"])
    if exported == 0 or exported not in judged or 0 not in judged:
        return 0.0
    return judged[exported] - judged[0]


def choose_controller(character: Character, vocabulary_key: str, mode: str = "auto",
                      path: Path | None = None) -> tuple[str, DancePolicy | None]:
    """The controller a dance uses and how the report names it: ("policy FILE", policy) or ("open-loop beat clock", None).

    `auto` takes the character's committed policy when it was trained on this very
    vocabulary and training improved on the clock by at least `MIN_GAIN` (a committed
    policy without beat feedback or balance guard exported at step 0 is the clock up to
    near-zero corrections, and costs the performance about 1.7x the time; one judged less
    than 0.01 better, on eight practice scores, is within their noise: the salamander's,
    +0.003 there, lost 0.004 ± 0.002 BAS to the clock on held-out moves and songs);
    `policy` takes it (or `path`) whatever vocabulary it practised on.
    """
    if mode not in CONTROLLERS:
        raise TrainingError(f"unknown controller {mode!r}: choose one of {', '.join(CONTROLLERS)}")
    if mode == "clock":
        return "open-loop beat clock", None
    committed = path is None
    path = Path(path) if path is not None else committed_policy(character)
    if path is None:
        if mode == "policy":
            raise TrainingError(f"no trained dance policy for {character.name}: train one with "
                                f"`coactive train-dance {character.name}` or use --controller clock")
        return "open-loop beat clock", None
    policy = load_policy(path)
    same = policy.meta.get("vocabulary") == vocabulary_key
    if mode == "auto" and not same:
        return f"open-loop beat clock (policy {path} practised another vocabulary)", None
    if mode == "auto" and committed and policy.meta.get("exported_steps") == 0 and not closed_loop(policy.control):
        return f"open-loop beat clock (policy {path} did not improve on it in training)", None
    gain = training_gain(policy.meta)
    if mode == "auto" and committed and gain < MIN_GAIN:
        return (f"open-loop beat clock (policy {path} improved on it by only {gain:+.3f} "
                f"validation BAS in training, under {MIN_GAIN})"), None
    return f"policy {path}" + ("" if same else " (practised another vocabulary)"), policy


def perform_with_policy(character: Character, score: Score, policy: DancePolicy | None, lead: float = 0.0,
                        fps: float = 30.0, speed_hz: float = 120.0, min_up: float = 0.3,
                        progress: Callable[[float], None] | None = None, log: list | None = None,
                        control: ControlConfig | None = None) -> Performance:
    """Simulate the score from rest under the policy and record it like `performance.perform` does.

    With `policy=None` the clocks take action 0 without beat feedback or balance guard, the open-loop beat clock itself. A
    `log` list gets (time, reward (imitation and beat timing), joint angles) of every control step,
    the reward weighted as the policy's `control` (or `control`, or today's defaults) weighs it.
    """
    control = policy.control if policy is not None else open_loop(control or ControlConfig())
    stage = Stage(character, control, lead)
    try:
        stage.begin(score)
        world = stage.world
        steps = int(np.ceil(score.duration / world.dt))
        frame_every = max(1, round(1 / (fps * world.dt)))
        speed_every = max(1, round(1 / (speed_hz * world.dt)))
        rec = {"ft": [], "pos": [], "orn": [], "st": [], "speed": []}
        fall = {"fell": False, "time": None, "reason": ""}
        count = [0]

        # at 30 fps a frame falls at the end of each control step, where the stage has just read the body
        sensed_frames = frame_every == stage.substeps
        forbidden = [stage._link_index[f] for f in world.forbidden]

        def frame(t: float, p: np.ndarray, q: np.ndarray, touched: bool, up: float) -> None:
            rec["ft"].append(t)
            rec["pos"].append(p)
            rec["orn"].append(q)
            if not fall["fell"]:
                if touched:
                    fall.update(fell=True, time=t, reason="a forbidden link touched the ground")
                elif up < min_up:
                    fall.update(fell=True, time=t, reason="the body flipped over")

        def sensed_frame() -> None:
            z = stage.sensed
            frame(stage.t, z["pos"], z["orn"], bool(z["contacts"][forbidden].any()),
                  float(rotate(z["orn"][0], np.array([0.0, 0.0, 1.0]))[2]))

        # a speed sample at the end of a control step is taken from the stage's own reading of the body
        sensed_speeds = stage.substeps % speed_every == 0

        def record(i: int) -> None:
            t = i * world.dt
            if i % frame_every == 0 and not sensed_frames:
                frame(t, *world.link_frames(), world.forbidden_contact(), world.root_up())
            if i % speed_every == 0 and not (sensed_speeds and i > 0 and i % stage.substeps == 0):
                rec["st"].append(t)
                rec["speed"].append(world.link_speeds().mean())

        def sensed_speed() -> None:
            rec["st"].append(stage.t)
            rec["speed"].append(stage.link_speeds().mean())

        def on_substep(i: int) -> None:
            count[0] = i
            if i <= steps:
                record(i)

        record(0)
        if sensed_frames:
            sensed_frame()
        zero = np.zeros(stage.joints)
        while count[0] < steps:
            action = policy.act(stage.observation()) if policy is not None else zero
            stage.advance(action, on_substep)
            if sensed_speeds and count[0] <= steps:
                sensed_speed()
            if sensed_frames and count[0] <= steps:
                sensed_frame()
            if log is not None:
                log.append((stage.t, stage.reward()[0], stage.sensed["angles"]))
            if progress:
                progress(stage.dt)
        return Performance(
            fps=1 / (frame_every * world.dt), frame_times=np.array(rec["ft"]), link_positions=np.array(rec["pos"]),
            link_orientations=np.array(rec["orn"]), speed_times=np.array(rec["st"]), body_speed=np.array(rec["speed"]),
            fell=fall["fell"], fall_time=fall["time"], fall_reason=fall["reason"], lead=lead,
            sim_seconds=steps * world.dt,
        )
    finally:
        stage.close()
