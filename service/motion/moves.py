"""Dance moves (seed §4.1.1, §4.2.1): one sinusoid per DOF, and random exploration (Algorithm 1).

A move is a (d, 2) array of (amplitude, frequency) per DOF; frequency 0 keeps the DOF
still. At global phase ψ the target pose is A·sin(f·ψ) (`move_pose`). `is_valid_move`
is the physics oracle and `random_exploration` finds a vocabulary; exploration gives
every active DOF of a move the same frequency (docs/design/motion.md says why).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from service.body.character import Character
from service.body.physics import World, rotate


def move_pose(move: np.ndarray, phase) -> np.ndarray:
    """Target pose(s) of a move at global phase ψ (scalar or (T,) array) -> (d,) or (T, d)."""
    amp, freq = move[:, 0], move[:, 1]
    phase = np.asarray(phase, dtype=float)
    return amp * np.sin(np.multiply.outer(phase, freq))


def active_dofs(move: np.ndarray) -> np.ndarray:
    return (move[:, 1] > 0) & (np.abs(move[:, 0]) > 1e-6)


def peak_frequency(move: np.ndarray) -> float:
    act = active_dofs(move)
    return float(move[act, 1].max()) if act.any() else 1.0


def mirror_move(character: Character, move: np.ndarray) -> np.ndarray:
    index, sign = character.mirror_permutation()
    out = move[index].copy()
    out[:, 0] *= sign
    return out


@dataclass(frozen=True)
class ValidityConfig:
    period: float = 1.0  # seconds per move period while validating (the seed's 1 s)
    periods: int = 4  # 8 beats at 120 BPM (two eight-counts): some moves flip the body only in the second half
    settle: float = 0.25  # seconds at rest before the move starts
    min_up: float = 0.3  # the root's up axis must keep this much of world z
    clearance: float = 0.006  # metres forbidden links must keep from the ground, a margin for transitions
    max_drift: float | None = None  # metres from the start; default 2.5 body lengths


def body_length(character: Character) -> float:
    with World(character) as w:
        w.set_pose(np.zeros(character.dof_count))
        pos, _ = w.link_frames()
    return float(np.ptp(pos, axis=0).max())


@dataclass
class Trajectory:
    """What a move did in physics: the inputs of its features and of the validity check."""

    dt: float
    joint_velocities: np.ndarray  # (T, d)
    link_positions: np.ndarray  # (T, L, 3)
    root_positions: np.ndarray  # (T, 3)
    forward: np.ndarray  # (3,)
    valid: bool
    reason: str = ""


def settle_at_rest(world: World, seconds: float) -> None:
    """Set the character at rest and hold the rest pose for `seconds`, so a move starts settled."""
    world.set_pose(np.zeros(world.character.dof_count))
    for _ in range(round(seconds / world.dt)):
        world.drive(np.zeros(world.character.dof_count))
        world.step()


def simulate_move(world: World, move: np.ndarray, config: ValidityConfig = ValidityConfig(),
                  rest_state: int | None = None, record_every: int = 4) -> Trajectory:
    """Perform a move from rest for `config.periods` periods and check that the character stays up."""
    ch = world.character
    if rest_state is None:
        settle_at_rest(world, config.settle)
    else:
        world.restore(rest_state)
    start, orn = world.root_pose()
    forward = rotate(orn, np.array([1.0, 0.0, 0.0]))
    max_drift = config.max_drift or 2.5 * body_length_cache(ch)
    n = round(config.periods * config.period / world.dt)
    rate = 2 * np.pi / config.period
    vels, links, roots = [], [], []
    valid, reason = True, ""
    for i in range(n):
        world.drive(move_pose(move, rate * (i + 1) * world.dt))
        world.step()
        if i % record_every == 0:
            vels.append(world.joint_state()[1])
            links.append(world.link_frames()[0])
            roots.append(world.root_pose()[0])
            if world.forbidden_contact():
                valid, reason = False, "forbidden link on the ground"
            elif config.clearance > 0 and world.forbidden_clearance(config.clearance) < config.clearance:
                valid, reason = False, "forbidden link too close to the ground"
            elif world.root_up() < config.min_up:
                valid, reason = False, "root flipped"
            elif np.linalg.norm((roots[-1] - start)[:2]) > max_drift:
                valid, reason = False, "drifted far from the start"
            elif not np.all(np.isfinite(vels[-1])):
                valid, reason = False, "simulation blew up"
            if not valid:
                break
    return Trajectory(
        dt=world.dt * record_every, joint_velocities=np.array(vels), link_positions=np.array(links),
        root_positions=np.array(roots), forward=forward, valid=valid, reason=reason,
    )


_LENGTHS: dict[str, float] = {}


def body_length_cache(character: Character) -> float:
    key = character.source_hash or character.name
    if key not in _LENGTHS:
        _LENGTHS[key] = body_length(character)
    return _LENGTHS[key]


def is_valid_move(world: World, move: np.ndarray, config: ValidityConfig = ValidityConfig(),
                  rest_state: int | None = None) -> bool:
    """The physics oracle: does the character perform the move without falling?

    Parameters
    ----------
    world : World
        A world holding the character.
    move : np.ndarray
        (d, 2) amplitude and frequency per DOF.
    config : ValidityConfig
        The period (1 s), how many periods, the settling time and the limits on tipping,
        forbidden-link clearance and drift.
    rest_state : int, optional
        A saved state of the character settled at rest; without one it settles first.

    Returns
    -------
    bool
        Whether the character stayed up for every period (see `simulate_move` for why not).
    """
    return simulate_move(world, move, config, rest_state).valid


def is_unique(move: np.ndarray, vocabulary: list[np.ndarray], threshold: float = 0.15) -> bool:
    """Unique when no move in the vocabulary has the same active DOFs and frequencies with all amplitudes within `threshold`."""
    act = active_dofs(move)
    for other in vocabulary:
        if not np.array_equal(act, active_dofs(other)) or not np.array_equal(move[act, 1], other[act, 1]):
            continue
        if np.abs(move[:, 0] - other[:, 0]).max() <= threshold:
            return False
    return True


def amplitude_limits(character: Character, scale: float = 0.8) -> np.ndarray:
    """Largest amplitude per DOF: a sinusoid about rest must stay inside the joint limits."""
    return scale * np.minimum(np.abs(character.lower), np.abs(character.upper))


@dataclass(frozen=True)
class ExplorationConfig:
    count: int = 24  # target number of moves m
    max_tries: int = 40  # consecutive failures before giving up
    active_probability: float = 0.3
    perturb: float = 0.15  # rad, std of amplitude perturbations
    seed: int = 0


def random_move(character: Character, rng: np.random.Generator, config: ExplorationConfig) -> np.ndarray:
    d = character.dof_count
    limit = amplitude_limits(character)
    active = (rng.random(d) < config.active_probability) & (limit > 1e-3)
    if not active.any():
        active[rng.choice(np.flatnonzero(limit > 1e-3))] = True
    move = np.zeros((d, 2))
    move[active, 0] = rng.uniform(-1, 1, active.sum()) * limit[active]
    move[active, 1] = 1.0
    return move


def vary_move(character: Character, base: np.ndarray, rng: np.random.Generator, config: ExplorationConfig) -> np.ndarray:
    """Mirror, perturb or mute a found move."""
    limit = amplitude_limits(character)
    kind = rng.integers(3)
    if kind == 0:
        move = mirror_move(character, base)
    else:
        move = base.copy()
        act = np.flatnonzero(active_dofs(move))
        if kind == 1 or len(act) < 2:
            move[act, 0] = np.clip(move[act, 0] + rng.normal(0, config.perturb, len(act)), -limit[act], limit[act])
        else:
            mute = rng.choice(act, size=rng.integers(1, max(2, len(act) // 2)), replace=False)
            move[mute] = 0.0
    return move


@dataclass
class ExplorationResult:
    moves: list[np.ndarray]
    trajectories: list[Trajectory]
    attempts: int
    failures: dict[str, int] = field(default_factory=dict)


def propose_move(character: Character, found: list[np.ndarray], rng: np.random.Generator,
                 config: ExplorationConfig = ExplorationConfig()) -> np.ndarray:
    """Algorithm 1's proposal: a random move, or with probability 0.5 a variant of one already found."""
    if not found or rng.random() < 0.5:
        return random_move(character, rng, config)
    return vary_move(character, found[rng.integers(len(found))], rng, config)


def random_exploration(
    character: Character,
    config: ExplorationConfig = ExplorationConfig(),
    validity: ValidityConfig = ValidityConfig(),
    progress: Callable[[int], None] | None = None,
) -> ExplorationResult:
    """Algorithm 1: random moves and variants of found ones, kept when valid and unique.

    Parameters
    ----------
    character : Character
        The body that dances.
    config : ExplorationConfig
        How many moves, consecutive failures before giving up, the share of active DOFs,
        the perturbation of variants and the seed.
    validity : ValidityConfig
        How each move is checked in physics (`is_valid_move`).
    progress : callable, optional
        Called with 1 for each move found.

    Returns
    -------
    ExplorationResult
        The moves found and their trajectories, the moves simulated, and the failures by reason.
    """
    rng = np.random.default_rng(config.seed)
    moves, trajs, failures = [], [], {}
    tries = attempts = 0
    with World(character) as world:
        settle_at_rest(world, validity.settle)
        rest = world.save()
        while len(moves) < config.count and tries < config.max_tries:
            move = propose_move(character, moves, rng, config)
            if not is_unique(move, moves):
                tries += 1
                failures["not unique"] = failures.get("not unique", 0) + 1
                continue
            attempts += 1
            traj = simulate_move(world, move, validity, rest_state=rest)
            if traj.valid:
                moves.append(move)
                trajs.append(traj)
                tries = 0
                if progress:
                    progress(1)
            else:
                tries += 1
                failures[traj.reason] = failures.get(traj.reason, 0) + 1
    return ExplorationResult(moves, trajs, attempts, failures)
