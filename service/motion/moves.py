"""Dance moves (seed §4.1.1, §4.2.1): one sinusoid per DOF, and random exploration (Algorithm 1).

A move is a (d, 2) array of (amplitude, frequency) per DOF; frequency 0 keeps the DOF
still. At global phase ψ the target pose is A·sin(f·ψ) (`move_pose`); a dance plays a DOF
slower than its move's base frequency shifted so that it too is at an extreme on the first
beat (`dance_pose`, `base_frequency`). `is_valid_move` is the physics oracle and
`random_exploration` finds a vocabulary. The calm move space (today's) gives every active DOF
of a move the same frequency (docs/design/motion.md says why); the bold one (`MOVE_SPACES`)
reaches the joint limits, plays DOFs at half time and moves mirror partners together.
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


def dance_pose(move: np.ndarray, phase) -> np.ndarray:
    """Target pose(s) of a move as a dance plays it at global phase ψ (scalar or (T,) array) -> (d,) or (T, d).

    A DOF at the move's base frequency plays A·sin(f·ψ), as `move_pose`; one at a share r of it
    (r = ½: half time) is shifted by (1 - r)·π/2, so that it is at an extreme on the first beat
    and every 1/r beats after it: a half-time DOF reaches its extreme every other beat. For a
    move whose DOFs all play at its base frequency this is `move_pose` exactly.
    """
    amp, freq = move[:, 0], move[:, 1]
    shift = np.where(freq > 0, (1.0 - freq / base_frequency(move)) * (np.pi / 2), 0.0)
    phase = np.asarray(phase, dtype=float)
    return amp * np.sin(np.multiply.outer(phase, freq) + shift)


def active_dofs(move: np.ndarray) -> np.ndarray:
    return (move[:, 1] > 0) & (np.abs(move[:, 0]) > 1e-6)


def peak_frequency(move: np.ndarray) -> float:
    act = active_dofs(move)
    return float(move[act, 1].max()) if act.any() else 1.0


def base_frequency(move: np.ndarray) -> float:
    """The frequency a dance puts on the beat: the move's highest, but at least 1 (the exploration's one frequency).

    So a move whose DOFs all play at ½ is a half-time move, reaching its extremes every
    other beat, instead of the same move as at 1 played at the beat's rate.
    """
    return max(peak_frequency(move), 1.0)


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
    holder: str = "clock"  # who kept the body up: "clock" (the open-loop beat clock) or "policy" (only the trained one)
    excursion: float = 0.0  # the bodies' median RMS excursion about their mean position, in body lengths (0: unmeasured)
    beat_alignment: float = 0.0  # BAS of the judged count's motion against its beats, best lead (0: unmeasured)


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
        world.drive(dance_pose(move, rate * (i + 1) * world.dt))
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
    """Largest amplitude per DOF: a sinusoid about rest must stay inside the dance ranges (the joint limits
    unless a character narrows them)."""
    return scale * np.minimum(np.abs(character.dance_lower), np.abs(character.dance_upper))


@dataclass(frozen=True)
class MoveSpace:
    """Where exploration draws moves from.

    `reach` "smaller" keeps each amplitude within `scale` times the smaller side of its
    joint's range, so the sinusoid never meets a limit; "larger" lets it reach the larger
    side, the PD target clipped to the range, so a knee that bends one way only bends fully
    on one beat and straightens on the other. `coordinated` is the chance that a fresh move is
    drawn in the babble's top coactivations, where the exploration is given them
    (`coordinated_move`). `half_time` is the chance that every active
    DOF of a random move plays at ½ (extremes every other beat), `mixed_time` that a random
    share of them do; `coupled` the chance that its DOFs move with their mirror partners, in
    phase (the move equals its mirror image: hops, rears, both hind limbs together) or in
    antiphase (the mirror image is the move half a period on: steps, weight shifts), even odds.
    """

    name: str
    reach: str = "smaller"
    scale: float = 0.8
    dance_ranges: bool = True  # within each DOF's dance range (`Joint.dance`), else its joint limits
    half_time: float = 0.0
    mixed_time: float = 0.0
    coupled: float = 0.0
    least: float = 0.0  # a random amplitude's smallest share of its limit, so bold moves are not mostly small
    # 0 in the bold space too: tried at 0.5 and not adopted (docs/bold.md, *Bold moves along the babble's coordinations*)
    coordinated: float = 0.0


MOVE_SPACES = {
    "calm": MoveSpace("calm"),
    "bold": MoveSpace("bold", reach="larger", scale=1.0, half_time=0.25, mixed_time=0.2, coupled=0.5, least=0.5,
                      dance_ranges=False),
}


def space_limits(character: Character, space: MoveSpace) -> np.ndarray:
    """Largest amplitude per DOF in a move space (see `MoveSpace.reach`): calm moves stay within each DOF's
    dance range, which a character may narrow below its joint limits, bold ones reach for the joint limits."""
    if space.dance_ranges:
        lower, upper = np.abs(character.dance_lower), np.abs(character.dance_upper)
    else:
        lower, upper = np.abs(character.lower), np.abs(character.upper)
    side = np.minimum(lower, upper) if space.reach == "smaller" else np.maximum(lower, upper)
    return space.scale * side


def in_calm_space(character: Character, move: np.ndarray) -> bool:
    """Whether a move lies in the calm space: every active DOF at the base frequency 1, within 0.8 x the smaller side."""
    act = active_dofs(move)
    limit = space_limits(character, MOVE_SPACES["calm"])
    return bool(np.all(move[act, 1] == 1.0) and np.all(np.abs(move[act, 0]) <= limit[act] + 1e-9))


@dataclass(frozen=True)
class ExplorationConfig:
    count: int = 24  # target number of moves m
    max_tries: int = 40  # consecutive failures before giving up
    active_probability: float = 0.3
    perturb: float = 0.15  # rad, std of amplitude perturbations
    seed: int = 0
    space: str = "calm"  # a key of MOVE_SPACES; "bold" adds its moves to the calm ones (service.dance.energy)
    basis: str = "joint"  # one of BASES: a sinusoid per DOF, or per excitation of the top `coactivations` coactivations
    coactivations: int = 4  # k of the coactivation basis


BASES = ("joint", "coactivation")
BASIS_LEAST = 0.3  # a basis move's busiest DOF reaches at least this share of its limit


def exploration_space(config: ExplorationConfig) -> MoveSpace:
    if config.space not in MOVE_SPACES:
        raise ValueError(f"unknown move space {config.space!r}: use one of {', '.join(MOVE_SPACES)}")
    return MOVE_SPACES[config.space]


def couple(character: Character, move: np.ndarray, in_phase: bool) -> np.ndarray:
    """The move with each active DOF's mirror partner set to follow it: in phase, the move becomes its own
    mirror image (a midline DOF that would break it is muted); in antiphase, its mirror image negated."""
    index, sign = character.mirror_permutation()
    out = move.copy()
    done: set[int] = set()
    for j in np.flatnonzero(active_dofs(move)):
        if j in done:
            continue
        k = int(index[j])
        done.update((int(j), k))
        a = sign[k] * move[j, 0] * (1.0 if in_phase else -1.0)
        if k == j:
            if not np.isclose(a, move[j, 0]):
                out[j] = 0.0
        else:
            out[k] = (a, move[j, 1])
    if not active_dofs(out).any():
        return move.copy()
    return out


def fit_in_limits(amplitude: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """The amplitudes scaled down as one, so the largest share of its limit is 1 (at most): scaling, unlike
    clipping each DOF, keeps the move's direction, its coordination of the joints."""
    share = np.max(np.abs(amplitude) / np.maximum(limit, 1e-9), initial=0.0)
    return amplitude / share if share > 1.0 else amplitude


def basis_move(character: Character, basis: np.ndarray, rng: np.random.Generator,
               config: ExplorationConfig) -> np.ndarray:
    """A random move in the coactivation basis: sinusoids on the excitations of a few coactivations.

    Each of the k rows of `basis` (C(k)) is excited with probability 1/2 (one at least) by a
    random signed excitation; the joint amplitudes are the excitations times C(k), scaled as
    one into the space's limits and then by a random share of them. All DOFs share the
    frequency and the phase (or its opposite: a negative amplitude), so the move's pose at
    every instant is a·C(k) for excitations a(t) that are sinusoids, and it lies in the span
    of the babble's top coactivations: a body babbled along another axis gets other moves.
    """
    space = exploration_space(config)
    limit = space_limits(character, space)
    direction = _basis_direction(basis, rng, limit)
    if direction is None:
        return random_move(character, rng, config)
    # the busiest DOF at a random share of its limit, at least BASIS_LEAST, so a move is seen
    return _basis_moved(direction * rng.uniform(max(space.least, BASIS_LEAST), 1.0), limit)


def _basis_direction(basis: np.ndarray, rng: np.random.Generator, limit: np.ndarray) -> np.ndarray | None:
    """Joint amplitudes of random signed excitations of about half the rows of `basis` (one at least), scaled as
    one so that the busiest DOF is at its `limit`; None where they move no DOF that has a range."""
    k = len(basis)
    active = rng.random(k) < 0.5
    if not active.any():
        active[rng.integers(k)] = True
    excitation = np.where(active, rng.uniform(-1.0, 1.0, k), 0.0)
    raw = excitation @ (basis / np.maximum(np.abs(basis).max(axis=1, keepdims=True), 1e-12))
    raw[limit <= 1e-3] = 0.0  # a DOF without range cannot take its share
    share = np.max(np.abs(raw) / np.maximum(limit, 1e-9))
    return None if share <= 0 else raw / share


def _basis_moved(amplitude: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """A (d, 2) move at the base frequency from joint amplitudes, the DOFs that barely move left still."""
    amplitude = fit_in_limits(amplitude, limit)
    amplitude = np.where(np.abs(amplitude) > 0.02 * np.maximum(limit, 1e-9), amplitude, 0.0)
    move = np.zeros((len(amplitude), 2))
    move[:, 0] = amplitude
    move[np.abs(amplitude) > 0, 1] = 1.0
    return move


def vary_basis_move(character: Character, base: np.ndarray, basis: np.ndarray, rng: np.random.Generator,
                    config: ExplorationConfig) -> np.ndarray:
    """Mirror a found basis move, or perturb its excitations (found by least squares): the variant stays in the span."""
    limit = space_limits(character, exploration_space(config))
    if rng.random() < 1 / 3:
        return mirror_move(character, base)
    excitation, *_ = np.linalg.lstsq(basis.T, base[:, 0], rcond=None)
    scale = np.abs(excitation).max() or 1.0
    excitation = excitation + rng.normal(0.0, config.perturb * scale, len(excitation))
    return _basis_moved(excitation @ basis, limit)


def random_move(character: Character, rng: np.random.Generator, config: ExplorationConfig) -> np.ndarray:
    space = exploration_space(config)
    d = character.dof_count
    limit = space_limits(character, space)
    active = (rng.random(d) < config.active_probability) & (limit > 1e-3)
    if not active.any():
        active[rng.choice(np.flatnonzero(limit > 1e-3))] = True
    move = np.zeros((d, 2))
    if space.least > 0:
        share = rng.uniform(space.least, 1.0, active.sum()) * rng.choice([-1.0, 1.0], active.sum())
    else:
        share = rng.uniform(-1, 1, active.sum())
    move[active, 0] = share * limit[active]
    move[active, 1] = 1.0
    if space.coupled > 0 and rng.random() < space.coupled:
        move = couple(character, move, in_phase=bool(rng.random() < 0.5))
    return timed(move, rng, space)


def timed(move: np.ndarray, rng: np.random.Generator, space: MoveSpace) -> np.ndarray:
    """The move with its DOFs at half time by the space's chances: all of them (`half_time`), a random share
    (`mixed_time`), or none; a space without half time draws nothing."""
    if space.half_time > 0 or space.mixed_time > 0:
        u, act = rng.random(), np.flatnonzero(active_dofs(move))
        if u < space.half_time:
            move[act, 1] = 0.5
        elif u < space.half_time + space.mixed_time and len(act) > 1:
            move[rng.choice(act, size=rng.integers(1, len(act)), replace=False), 1] = 0.5
    return move


def coordinated_move(character: Character, coordination: np.ndarray, rng: np.random.Generator,
                     config: ExplorationConfig) -> np.ndarray:
    """A random move along the babble's top coactivations `coordination` (C(k)): random signed excitations
    turned into joint amplitudes, as `basis_move` draws them, then timed as the space times its moves (`timed`).

    Independent random DOFs with random signs mostly cancel one another (a snake bent left at
    one joint and right at the next barely moves); the babble's coactivations are the ways
    the body's joints moved together, so a move along them moves the whole body, as a
    chain's bend or a pair of limbs in step does. Its size is drawn between the calm space's
    edge and the space's limits: inside the calm space it would be tiered calm whatever it
    moves (`service.dance.energy.energy_tiers`), and the calm vocabulary explores there.
    """
    space = exploration_space(config)
    limit = space_limits(character, space)
    direction = _basis_direction(coordination, rng, limit)
    if direction is None:
        return random_move(character, rng, config)
    calm_share = np.max(np.abs(direction) / np.maximum(space_limits(character, MOVE_SPACES["calm"]), 1e-9))
    return timed(_basis_moved(direction * rng.uniform(min(1.0 / calm_share, 1.0), 1.0), limit), rng, space)


def vary_move(character: Character, base: np.ndarray, rng: np.random.Generator, config: ExplorationConfig) -> np.ndarray:
    """Mirror, perturb or mute a found move (in the bold space, also switch it between full and half time)."""
    space = exploration_space(config)
    limit = space_limits(character, space)
    kind = rng.integers(4 if space.half_time > 0 else 3)
    if kind == 0:
        move = mirror_move(character, base)
    elif kind == 3:
        move = base.copy()
        act = active_dofs(move)
        move[act, 1] = 1.5 - move[act, 1]  # 1 <-> 0.5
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
                 config: ExplorationConfig = ExplorationConfig(), basis: np.ndarray | None = None,
                 coordination: np.ndarray | None = None) -> np.ndarray:
    """Algorithm 1's proposal: a random move, or with probability 0.5 a variant of one already found.

    With a `basis` (C(k), (k, d)) the moves are drawn in the coactivation basis (`basis_move`).
    Without one, a `coordination` (C(k)) lets a space with `MoveSpace.coordinated` draw that
    share of its fresh moves along it (`coordinated_move`); their variants are per DOF.
    """
    fresh = not found or rng.random() < 0.5
    if basis is not None:
        if fresh:
            return basis_move(character, basis, rng, config)
        return vary_basis_move(character, found[rng.integers(len(found))], basis, rng, config)
    if fresh:
        space = exploration_space(config)
        if coordination is not None and space.coordinated > 0 and rng.random() < space.coordinated:
            return coordinated_move(character, coordination, rng, config)
        return random_move(character, rng, config)
    return vary_move(character, found[rng.integers(len(found))], rng, config)


def random_exploration(
    character: Character,
    config: ExplorationConfig = ExplorationConfig(),
    validity: ValidityConfig = ValidityConfig(),
    progress: Callable[[int], None] | None = None,
    oracle: Callable[[np.ndarray], Trajectory] | None = None,
    known: list[np.ndarray] | None = None,
    basis: np.ndarray | None = None,
    coordination: np.ndarray | None = None,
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
    oracle : callable, optional
        Judges a move instead of `simulate_move` (the bold space's is the controller that will
        dance it, `service.dance.energy.judge_move`); it returns the move's Trajectory.
    known : list of moves, optional
        Moves found before (the calm ones, for the bold space): new moves must be unique against them too.
    basis : np.ndarray, optional
        C(k), (k, d): moves are drawn in this coactivation basis (`basis_move`) instead of per DOF.
    coordination : np.ndarray, optional
        C(k), (k, d), without a `basis`: the share `MoveSpace.coordinated` of fresh moves is drawn
        along it (`coordinated_move`), the rest per DOF.

    Returns
    -------
    ExplorationResult
        The moves found and their trajectories, the moves simulated, and the failures by reason.
    """
    rng = np.random.default_rng(config.seed)
    moves, trajs, failures = [], [], {}
    known = list(known or [])
    tries = attempts = 0
    with World(character) as world:
        settle_at_rest(world, validity.settle)
        rest = world.save()
        while len(moves) < config.count and tries < config.max_tries:
            move = propose_move(character, moves, rng, config, basis, coordination)
            if not is_unique(move, moves) or not is_unique(move, known):
                tries += 1
                failures["not unique"] = failures.get("not unique", 0) + 1
                continue
            attempts += 1
            traj = oracle(move) if oracle is not None else simulate_move(world, move, validity, rest_state=rest)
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
