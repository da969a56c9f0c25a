"""Motor babble (seed §3.1): random point-to-point PD micro behaviours, recorded as a pose corpus.

`babble(character, config)` runs the episodes and returns a `BabbleCorpus`. An episode
starts from a random pose and velocity within the babble ranges (`babble_ranges`, which
the preferred axis of motion reshapes), drives the PD towards a random target
(`sample_target`) for 0.5 s and records the joint angles at 30 Hz; an episode that blows
up or touches the ground with a forbidden link is discarded whole. The corpus is
mirrored left/right. Details: docs/design/motion.md.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from service.body.character import Character
from service.body.physics import World
from service.executor import fork_map

PREFERRED_AXES = ("character", "vertical", "lateral", "none")


@dataclass(frozen=True)
class BabbleConfig:
    episodes: int = 200
    duration: float = 0.5
    record_hz: float = 30.0
    follow_probability: float = 0.5
    max_joint_velocity: float = 80.0  # rad/s; near pybullet's cap of 100, only a blow-up gets here
    mirror: bool = True
    seed: int = 0
    preferred_axis: str = "character"
    workers: int = 1


@dataclass
class BabbleCorpus:
    poses: np.ndarray  # (m, d) joint angles, mirrored poses appended after the originals
    episode: np.ndarray  # (m,) episode index of each pose (mirrored poses keep their episode)
    mirrored: np.ndarray  # (m,) bool
    kept: int
    discarded: int
    config: BabbleConfig
    seconds: float = 0.0  # wall time of the babble
    steps: int = 0  # physics steps simulated, kept and discarded episodes together

    @property
    def poses_per_second(self) -> float:
        """Recorded (unmirrored) poses per wall-clock second."""
        return (len(self.poses) // (2 if self.config.mirror else 1)) / self.seconds if self.seconds else 0.0

    def summary(self) -> str:
        return (f"{len(self.poses)} poses from {self.kept} of {self.kept + self.discarded} episodes "
                f"in {self.seconds:.1f} s on {self.config.workers} worker(s)")

    def save(self, path) -> None:
        np.savez_compressed(
            path, poses=self.poses, episode=self.episode, mirrored=self.mirrored,
            kept=self.kept, discarded=self.discarded, seconds=self.seconds, steps=self.steps,
            config=np.array(list(asdict(self.config).items()), dtype=object),
        )

    @classmethod
    def load(cls, path) -> "BabbleCorpus":
        z = np.load(path, allow_pickle=True)
        return cls(
            poses=z["poses"], episode=z["episode"], mirrored=z["mirrored"],
            kept=int(z["kept"]), discarded=int(z["discarded"]), config=BabbleConfig(**dict(z["config"].tolist())),
            seconds=float(z["seconds"]) if "seconds" in z else 0.0, steps=int(z["steps"]) if "steps" in z else 0,
        )


def babble_ranges(character: Character, preferred_axis: str = "character") -> tuple[np.ndarray, np.ndarray]:
    """(d, 2) angle and (d, 2) initial-velocity ranges babble samples, for a preferred axis of motion."""
    if preferred_axis not in PREFERRED_AXES:
        raise ValueError(f"preferred_axis must be one of {PREFERRED_AXES}, got {preferred_axis!r}")
    angle, velocity = character.babble_angle.copy(), character.babble_velocity.copy()
    if preferred_axis == "character":
        return angle, velocity
    lower, upper = character.lower, character.upper
    keep = {"vertical": 1, "lateral": 2}.get(preferred_axis)  # index of yaw / pitch within (roll, yaw, pitch)
    for j, s in zip(character.joints, character.dof_slices):
        if j.type == "revolute":
            if keep is not None and abs(j.axis[2 if keep == 1 else 1]) < 0.5:
                angle[s], velocity[s] = 0.0, 0.0
            continue
        widest_a = angle[s][np.argmax(np.diff(angle[s], axis=1))].copy()
        widest_v = velocity[s][np.argmax(np.diff(velocity[s], axis=1))].copy()
        for k in range(3):
            i = s.start + k
            if keep is None or k == keep:
                angle[i] = np.clip(widest_a, lower[i], upper[i])
                velocity[i] = widest_v
            else:
                angle[i], velocity[i] = 0.0, 0.0
    return angle, velocity


def sample_target(character: Character, rng: np.random.Generator, follow_probability: float = 0.5,
                  angle: np.ndarray | None = None) -> np.ndarray:
    """A babble target pose: uniform per joint, or the parent's target where the joint follows its parent."""
    angle = character.babble_angle if angle is None else angle
    lo, hi = angle.T
    target = rng.uniform(lo, hi)
    slices = dict(zip((j.name for j in character.joints), character.dof_slices))
    for j in character.joints:  # file order puts parents first
        parent = character.parent_joint(j)
        if j.follow_parent and parent is not None and parent.dof_count == j.dof_count:
            if rng.random() < follow_probability:
                s, ps = slices[j.name], slices[parent.name]
                target[s] = np.clip(target[ps], angle[s, 0], angle[s, 1])
    return target


def run_episode(world: World, rng: np.random.Generator, config: BabbleConfig, start_state: int,
                ranges: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
    """One micro behaviour; returns the recorded poses, or None when the episode is discarded."""
    ch = world.character
    angle, velocity = ranges or babble_ranges(ch, config.preferred_axis)
    world.restore(start_state)
    world.set_pose(rng.uniform(*angle.T), rng.uniform(*velocity.T))
    target = sample_target(ch, rng, config.follow_probability, angle)
    steps_per_sample = max(1, round(1.0 / (config.record_hz * world.dt)))
    samples = round(config.duration * config.record_hz)
    poses = np.empty((samples, ch.dof_count))
    world.drive(target)
    for i in range(samples):
        world.step(steps_per_sample)
        angles, velocities = world.joint_state()
        if not np.all(np.isfinite(velocities)) or np.abs(velocities).max() > config.max_joint_velocity:
            return None
        if world.forbidden_contact():
            return None
        poses[i] = angles
    return poses


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of one episode: a function of the seed and the episode index only."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(episode,)))


def run_episodes(character: Character, config: BabbleConfig, episodes: range) -> list[tuple[int, np.ndarray | None, int]]:
    """(episode, poses or None, physics steps) for a run of episodes, in a fresh world."""
    ranges = babble_ranges(character, config.preferred_axis)
    out = []
    with World(character) as world:
        world.set_pose(np.zeros(character.dof_count))
        start = world.save()
        for e in episodes:
            poses = run_episode(world, episode_rng(config.seed, e), config, start, ranges)
            out.append((e, poses, round(world.time / world.dt)))  # restore() zeroed the clock
    return out


def _chunks(n: int, workers: int) -> list[range]:
    size = max(1, min(16, -(-n // (4 * workers))))
    return [range(a, min(n, a + size)) for a in range(0, n, size)]


def _run_chunk(args):
    return run_episodes(*args)


def mirror_poses(character: Character, poses: np.ndarray) -> np.ndarray:
    index, sign = character.mirror_permutation()
    return poses[:, index] * sign


def babble(
    character: Character,
    config: BabbleConfig = BabbleConfig(),
    progress: Callable[[int], None] | None = None,
) -> BabbleCorpus:
    """Run motor babble and return its pose corpus.

    Parameters
    ----------
    character : Character
        The body that babbles.
    config : BabbleConfig
        Episodes, their duration and recording rate (30 Hz), the follow-parent
        probability, the velocity cap, mirroring, the seed, the preferred axis of motion
        and the worker processes.
    progress : callable, optional
        Called with the number of episodes each finished chunk held.

    Returns
    -------
    BabbleCorpus
        The kept episodes' poses in episode order (mirrored copies appended), the same for
        any number of workers.

    Raises
    ------
    ValueError
        For an unknown preferred axis.
    RuntimeError
        When every episode was discarded.
    """
    babble_ranges(character, config.preferred_axis)  # reject a bad axis before starting workers
    t0 = time.perf_counter()
    chunks = _chunks(config.episodes, max(1, config.workers))
    results: list = []
    for part in fork_map(_run_chunk, [(character, config, c) for c in chunks], config.workers):
        results += part
        if progress:
            progress(len(part))
    return corpus_from_episodes(character, config, results, time.perf_counter() - t0)


def corpus_from_episodes(character: Character, config: BabbleConfig, results: list, seconds: float = 0.0) -> BabbleCorpus:
    """The corpus of every episode's (episode, poses or None, steps), in episode order, mirrored if configured."""
    results = sorted(results, key=lambda r: r[0])
    kept = [(e, p) for e, p, _ in results if p is not None]
    steps = sum(s for *_, s in results)
    if not kept:
        raise RuntimeError(
            f"motor babble of {character.name!r} kept no episode of {config.episodes}: every one exploded or "
            "touched the ground with a forbidden link; check the babble ranges and PD gains"
        )
    poses = np.concatenate([p for _, p in kept])
    episode = np.concatenate([np.full(len(p), e) for e, p in kept])
    mirrored = np.zeros(len(poses), dtype=bool)
    if config.mirror:
        poses = np.concatenate([poses, mirror_poses(character, poses)])
        episode = np.concatenate([episode, episode])
        mirrored = np.concatenate([mirrored, ~mirrored])
    return BabbleCorpus(poses, episode, mirrored, len(kept), config.episodes - len(kept), config,
                        seconds=seconds, steps=steps)
