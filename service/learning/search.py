"""The move-search toolkit that both discovery methods share: the oracle on cached worlds, the corpora
of judged moves, and batched random search (Algorithm 1's proposals, or uniform moves).

Every batch is proposed from the seeded random state before any of it is simulated and
its results are taken in order, so what is found does not depend on the worker count.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from service.body.character import Character
from service.body.physics import World
from service.dance.controller import load_policy
from service.dance.energy import judge_move
from service.dance.vocabulary import Vocabulary, VocabularyError, vocabulary_of
from service.motion.moves import (
    MOVE_SPACES,
    ExplorationConfig,
    Trajectory,
    ValidityConfig,
    is_unique,
    propose_move,
    simulate_move,
    space_limits,
)

Found = Callable[[int, int], None]  # (valid unique moves found, physics validations spent)


class DiscoveryError(VocabularyError):
    """Discovery that cannot run as asked; the message names the problem and what to do."""


_WORLDS: dict[str, tuple[World, int]] = {}


def _world(character: Character) -> tuple[World, int]:
    """This process's world of the character and its settled rest state, made once."""
    key = f"{character.name}-{character.source_hash}"
    if key not in _WORLDS:
        world = World(character)
        world.set_pose(np.zeros(character.dof_count))
        for _ in range(round(ValidityConfig().settle / world.dt)):
            world.drive(np.zeros(character.dof_count))
            world.step()
        _WORLDS[key] = (world, world.save())
    return _WORLDS[key]


_POLICIES: dict[str, object] = {}

Judge = tuple  # (policy file or None, lead in seconds): the bold space's oracle, `energy.judge_move`


def validate(job: tuple) -> Trajectory:
    """The physics oracle for one move (executor.map's fn): (character, move, validity) on a world cached per
    process and per character, or with a fourth item, a Judge, the controller that will dance it
    (`energy.judge_move`: the open-loop clock, else the policy file when given, its policy loaded once per process)."""
    character, move, validity, *judge = job
    if judge and judge[0] is not None:
        path, lead = judge[0]
        if path is not None and path not in _POLICIES:
            _POLICIES[path] = load_policy(path)
        return judge_move(character, move, _POLICIES.get(path) if path is not None else None, lead)
    world, rest = _world(character)
    return simulate_move(world, move, validity, rest_state=rest)


def close_worlds() -> None:
    """Disconnect this process's cached worlds."""
    for world, _ in _WORLDS.values():
        world.close()
    _WORLDS.clear()


class InProcess:
    """The smallest executor: `map` in this process (what LocalExecutor(1) does, without its threads)."""

    def map(self, fn, items, chunksize: int = 1) -> list:
        return [fn(item) for item in items]

    def shutdown(self) -> None:
        pass


@dataclass
class Corpora:
    """What the oracle said so far: valid unique moves with their runs, invalid moves, validations spent."""

    valid: list[np.ndarray] = field(default_factory=list)
    trajectories: list[Trajectory] = field(default_factory=list)
    invalid: list[np.ndarray] = field(default_factory=list)
    validations: int = 0
    failures: dict[str, int] = field(default_factory=dict)

    def judge(self, character: Character, moves: list[np.ndarray], executor, validity: ValidityConfig,
              want: int | None = None, judge: Judge | None = None) -> int:
        """Validate moves in parallel; valid and unique go to `valid` (up to `want` in all), the rest to `invalid`.
        With a `judge` (the bold space), the controller that will dance a move validates it."""
        results = executor.map(validate, [(character, m, validity, judge) for m in moves])
        self.validations += len(moves)
        added = 0
        for move, traj in zip(moves, results):
            if not traj.valid:
                self.invalid.append(move)
                self.failures[traj.reason] = self.failures.get(traj.reason, 0) + 1
            elif (want is None or len(self.valid) < want) and is_unique(move, self.valid):
                self.valid.append(move)
                self.trajectories.append(traj)
                added += 1
        return added


def unique_batch(candidates, known: list[np.ndarray], size: int) -> list[np.ndarray]:
    """Up to `size` candidates, each unique against `known` and the ones taken before it."""
    taken: list[np.ndarray] = []
    for move in candidates:
        if len(taken) == size:
            break
        if is_unique(move, known) and is_unique(move, taken):
            taken.append(move)
    return taken


def exploration_moves(character: Character, found: list[np.ndarray], n: int, rng: np.random.Generator,
                      config: ExplorationConfig = ExplorationConfig()) -> list[np.ndarray]:
    """`n` of Algorithm 1's proposals (`moves.propose_move`) around the moves found so far."""
    return [propose_move(character, found, rng, config) for _ in range(n)]


def uniform_moves(character: Character, n: int, rng: np.random.Generator, frequency: float = 1.0,
                  space: str = "calm") -> list[np.ndarray]:
    """Moves drawn uniformly over the space the generator covers: each DOF muted or not with even odds,
    amplitude uniform within the move space's limits (`moves.space_limits`)."""
    limit = space_limits(character, MOVE_SPACES[space])
    movable = limit > 1e-3
    out = []
    for _ in range(n):
        active = (rng.random(character.dof_count) < 0.5) & movable
        if not active.any():
            active[rng.choice(np.flatnonzero(movable))] = True
        move = np.zeros((character.dof_count, 2))
        move[active, 0] = rng.uniform(-1, 1, active.sum()) * limit[active]
        move[active, 1] = frequency
        out.append(move)
    return out


def search(character: Character, method: str, count: int, budget: int, seed: int, executor,
           validity: ValidityConfig = ValidityConfig(), batch: int = 8, progress: Found | None = None,
           max_stall: int = 8, space: str = "calm", judge: Judge | None = None,
           known: list[np.ndarray] | None = None) -> Corpora:
    """Random discovery in batches: Algorithm 1's proposals ("random") or uniform moves ("uniform") in a move
    space, each move unique against `known` too and validated by `judge` when given (the bold space's)."""
    rng = np.random.default_rng(seed)
    corpora = Corpora()
    config = ExplorationConfig(space=space)
    known = list(known or [])
    stall = 0
    while len(corpora.valid) < count and corpora.validations < budget and stall < max_stall:
        size = min(batch, budget - corpora.validations)
        if method == "random":
            candidates = exploration_moves(character, corpora.valid, 4 * size, rng, config)
        else:
            candidates = uniform_moves(character, 4 * size, rng, space=space)
        moves = unique_batch(candidates, corpora.valid + known, size)
        if not moves:
            stall += 1
            continue
        stall = 0
        corpora.judge(character, moves, executor, validity, want=count, judge=judge)
        if progress:
            progress(len(corpora.valid), corpora.validations)
    return corpora


def vocabulary_from(character: Character, corpora: Corpora) -> Vocabulary:
    """Features, move graph and PD lags of the valid moves, as `build_vocabulary` makes them."""
    if not corpora.valid:
        raise DiscoveryError(
            f"no valid dance move found for {character.name!r} in {corpora.validations} physics validations "
            f"({corpora.failures}); check its joint limits and forbidden links, or raise the budget"
        )
    return vocabulary_of(character, corpora.valid, corpora.trajectories, corpora.validations)
