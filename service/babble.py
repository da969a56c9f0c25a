"""Motor babble (seed §3.1): random point-to-point PD micro behaviours, recorded as a pose corpus.

An episode starts the character from a random pose and angular velocity drawn
uniformly from its babble ranges, picks a random target pose (each joint uniform, or
equal to its parent's target with probability 0.5 where the character says so), drives
the PD controllers towards it for 0.5 s and records the joint angles at 30 Hz. An
episode whose joint velocities explode or whose forbidden links touch the ground is
discarded whole. The corpus is mirrored left/right.
"""

from __future__ import annotations

from dataclasses import dataclass, asdict
from typing import Callable

import numpy as np

from service.character import Character
from service.physics import World


@dataclass(frozen=True)
class BabbleConfig:
    episodes: int = 200
    duration: float = 0.5
    record_hz: float = 30.0
    follow_probability: float = 0.5
    max_joint_velocity: float = 80.0  # rad/s; near pybullet's cap of 100, only a blow-up gets here
    mirror: bool = True
    seed: int = 0


@dataclass
class BabbleCorpus:
    poses: np.ndarray  # (m, d) joint angles, mirrored poses appended after the originals
    episode: np.ndarray  # (m,) episode index of each pose (mirrored poses keep their episode)
    mirrored: np.ndarray  # (m,) bool
    kept: int
    discarded: int
    config: BabbleConfig

    def save(self, path) -> None:
        np.savez_compressed(
            path, poses=self.poses, episode=self.episode, mirrored=self.mirrored,
            kept=self.kept, discarded=self.discarded, config=np.array(list(asdict(self.config).items()), dtype=object),
        )

    @classmethod
    def load(cls, path) -> "BabbleCorpus":
        z = np.load(path, allow_pickle=True)
        return cls(
            poses=z["poses"], episode=z["episode"], mirrored=z["mirrored"],
            kept=int(z["kept"]), discarded=int(z["discarded"]), config=BabbleConfig(**dict(z["config"].tolist())),
        )


def sample_target(character: Character, rng: np.random.Generator, follow_probability: float = 0.5) -> np.ndarray:
    """A babble target pose: uniform per joint, or the parent's target where the joint follows its parent."""
    lo, hi = character.babble_angle.T
    target = rng.uniform(lo, hi)
    slices = dict(zip((j.name for j in character.joints), character.dof_slices))
    for j in character.joints:  # file order puts parents first
        parent = character.parent_joint(j)
        if j.follow_parent and parent is not None and parent.dof_count == j.dof_count:
            if rng.random() < follow_probability:
                s, ps = slices[j.name], slices[parent.name]
                target[s] = np.clip(target[ps], character.babble_angle[s, 0], character.babble_angle[s, 1])
    return target


def run_episode(world: World, rng: np.random.Generator, config: BabbleConfig, start_state: int) -> np.ndarray | None:
    """One micro behaviour; returns the recorded poses, or None when the episode is discarded."""
    ch = world.character
    world.restore(start_state)
    lo, hi = ch.babble_angle.T
    vlo, vhi = ch.babble_velocity.T
    world.set_pose(rng.uniform(lo, hi), rng.uniform(vlo, vhi))
    target = sample_target(ch, rng, config.follow_probability)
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


def mirror_poses(character: Character, poses: np.ndarray) -> np.ndarray:
    index, sign = character.mirror_permutation()
    return poses[:, index] * sign


def babble(
    character: Character,
    config: BabbleConfig = BabbleConfig(),
    progress: Callable[[int], None] | None = None,
) -> BabbleCorpus:
    """Run `config.episodes` babble episodes (seeded) and return the corpus."""
    rng = np.random.default_rng(config.seed)
    with World(character) as world:
        world.set_pose(np.zeros(character.dof_count))
        start = world.save()
        kept, episodes = [], []
        for e in range(config.episodes):
            poses = run_episode(world, rng, config, start)
            if poses is not None:
                kept.append(poses)
                episodes.append(np.full(len(poses), e))
            if progress:
                progress(1)
    if not kept:
        raise RuntimeError(
            f"motor babble of {character.name!r} kept no episode of {config.episodes}: every one exploded or "
            "touched the ground with a forbidden link; check the babble ranges and PD gains"
        )
    poses, episode = np.concatenate(kept), np.concatenate(episodes)
    mirrored = np.zeros(len(poses), dtype=bool)
    if config.mirror:
        poses = np.concatenate([poses, mirror_poses(character, poses)])
        episode = np.concatenate([episode, episode])
        mirrored = np.concatenate([mirrored, ~mirrored])
    return BabbleCorpus(poses, episode, mirrored, len(kept), config.episodes - len(kept), config)
