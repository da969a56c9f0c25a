"""A character's move vocabulary: moves, their features, the move graph and the PD lags.

Everything the choreographer and the performer need about a character's moves, built
once (random exploration, features from each move's validation run) and cached.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from service.body.character import Character
from service.dance.performance import Score, measure_lags
from service.motion.move_graph import MoveFeatures, MoveGraph, build_move_graph, move_features
from service.motion.moves import ExplorationConfig, ValidityConfig, active_dofs, random_exploration
from service.store import atomic_path, write_json


class VocabularyError(ValueError):
    """A saved vocabulary that cannot be danced; the message names the problem and what to do."""


@dataclass
class Vocabulary:
    moves: np.ndarray  # (n, d, 2)
    features: list[MoveFeatures]
    graph: MoveGraph
    lag: float  # seconds the body trails its PD targets, over all the moves: the clock's lead
    attempts: int  # physics validations spent finding the moves
    lags: np.ndarray | None = None  # (n,) seconds the body trails each move's targets
    # the bold vocabulary's (service.dance.energy); None for a calm one, whose moves are all calm and the clock's
    tiers: list[str] | None = None  # each move's energy tier: "calm", "lively" or "bold"
    holders: list[str] | None = None  # who keeps each move up: "clock", or "policy" (the clock must not dance it)
    excursions: list[float] | None = None  # each move's median body excursion when judged, in body lengths
    judged_with: str | None = None  # hash of the policy file that judged the moves (`energy.policy_hash`)
    space: str = "calm"  # the move space explored: "calm" or "bold"

    def __post_init__(self):
        """Each move's features carry its tier (calm throughout without tiers), so that the choreography,
        given only features, can favour a tier."""
        tiers = self.tiers if self.tiers is not None else ["calm"] * len(self.features)
        if len(tiers) != len(self.features):
            raise VocabularyError(f"the vocabulary has {len(self.features)} moves but {len(tiers)} tiers; "
                                  "build it again")
        self.features = [f if f.tier == t else replace(f, tier=t) for f, t in zip(self.features, tiers)]

    def __len__(self) -> int:
        return len(self.moves)

    @property
    def own_lags(self) -> np.ndarray:
        """(n,) seconds each move is led by when danced: its own lag, or the vocabulary's one `lag` for each."""
        return np.full(len(self.moves), self.lag) if self.lags is None else np.asarray(self.lags, dtype=float)

    @property
    def move_leads(self) -> np.ndarray:
        """Seconds each move runs ahead of the clock's lead `lag`: its own lag's excess."""
        return np.zeros(len(self.moves)) if self.lags is None else np.asarray(self.lags) - self.lag

    def score(self, beats: np.ndarray, count_beats: np.ndarray, move_ids, duration: float) -> Score:
        """The Score that plays these moves, one per eight-count, each led by its own lag, over the song's whole
        beat grid: the beats before the first count dance its move as a pickup, those after the last its move."""
        ids = np.asarray(move_ids, dtype=int)
        return Score(beats=np.asarray(beats), count_beats=np.asarray(count_beats), moves=[self.moves[i] for i in ids],
                     duration=float(duration), leads=self.move_leads[ids], whole_grid=True)

    def save(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / "moves.npy") as tmp:
            np.save(tmp, self.moves)
        write_json(folder / "vocabulary.json", {
            "features": [f.to_dict() for f in self.features],
            "graph": self.graph.to_dict(),
            "lag": self.lag,
            "lags": None if self.lags is None else [float(x) for x in self.lags],
            "attempts": self.attempts,
            **({} if self.space == "calm" else {"space": self.space, "tiers": self.tiers, "holders": self.holders,
                                               "excursions": self.excursions, "judged_with": self.judged_with}),
        })

    @classmethod
    def load(cls, folder: Path) -> "Vocabulary":
        meta = json.loads((folder / "vocabulary.json").read_text())
        return cls(
            moves=np.load(folder / "moves.npy"),
            features=[MoveFeatures.from_dict(f) for f in meta["features"]],
            graph=MoveGraph.from_dict(meta["graph"]),
            lag=float(meta["lag"]),
            attempts=int(meta["attempts"]),
            lags=None if meta.get("lags") is None else np.array(meta["lags"], dtype=float),
            tiers=meta.get("tiers"), holders=meta.get("holders"), excursions=meta.get("excursions"),
            judged_with=meta.get("judged_with"), space=meta.get("space", "calm"),
        )


def build_vocabulary(character: Character, config: ExplorationConfig = ExplorationConfig(),
                     validity: ValidityConfig = ValidityConfig(),
                     progress: Callable[[int], None] | None = None, workers: int = 1,
                     basis: np.ndarray | None = None) -> Vocabulary:
    """Algorithm 1's moves, then their features, graph and lags (the lags on up to `workers` processes).

    With a `basis` (C(k) of the character's babble) the moves are drawn in the coactivation basis.
    """
    found = random_exploration(character, config, validity, progress, basis=basis)
    if not found.moves:
        raise RuntimeError(
            f"no valid dance move found for {character.name!r} in {found.attempts} tries "
            f"({found.failures}); check its joint limits and forbidden links"
        )
    return vocabulary_of(character, found.moves, found.trajectories, found.attempts, workers)


def vocabulary_of(character: Character, moves: list[np.ndarray], trajectories: list, attempts: int,
                  workers: int = 1, lags: bool = True) -> Vocabulary:
    """Features (from each move's validation run), move graph and PD lags of found moves (`lags` False: the
    caller measures them, and the vocabulary gets none)."""
    features = [
        move_features(t.joint_velocities, t.link_positions, t.root_positions, t.forward, t.dt,
                      active_dofs(m), joints=character.dof_slices)
        for m, t in zip(moves, trajectories)
    ]
    lag, per_move = measure_lags(character, moves, workers=workers) if lags else (0.0, None)
    return Vocabulary(
        moves=np.array(moves),
        features=features,
        graph=build_move_graph(features),
        lag=lag,
        attempts=attempts,
        lags=per_move,
    )


def load_saved(character: Character, folder: str | os.PathLike) -> Vocabulary:
    """A vocabulary saved by `coactive moves`, refused with a clear message when it is missing or of another body."""
    folder = Path(folder)
    if not (folder / "moves.npy").is_file() or not (folder / "vocabulary.json").is_file():
        raise VocabularyError(f"{folder} holds no saved vocabulary (moves.npy and vocabulary.json); "
                             f"make one with `coactive moves {character.name} -o {folder}`")
    try:
        vocab = Vocabulary.load(folder)
    except (ValueError, KeyError, OSError) as e:
        raise VocabularyError(f"{folder}: the saved vocabulary cannot be read ({e}); make it again with "
                             f"`coactive moves {character.name} -o {folder}`") from None
    if vocab.moves.ndim != 3 or vocab.moves.shape[1:] != (character.dof_count, 2) or len(vocab) == 0:
        raise VocabularyError(f"{folder}: the saved moves have shape {vocab.moves.shape}, but {character.name} "
                             f"needs (n, {character.dof_count}, 2); it was made for another character")
    return vocab
