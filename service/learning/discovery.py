"""Move discovery: a character's vocabulary found by the GAN (Algorithm 2) or by random search.

`discover_moves` is the front door of `coactive moves` and the service's discovery jobs;
both methods spend physics validations through an executor's `map` (local processes or
Ray), with the shared toolkit of `service.learning.search`.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from service.body.character import Character, load
from service.dance.vocabulary import Vocabulary
from service.learning.gan import GanConfig, gan_discovery
from service.learning.search import DiscoveryError, Found, InProcess, search, vocabulary_from
from service.motion.moves import ValidityConfig

METHODS = ("gan", "random", "uniform")


def discover_moves(character: Character | str | os.PathLike, method: str = "gan", count: int = 24, seed: int = 0,
                   executor=None, progress: Found | None = None, budget: int | None = None,
                   validity: ValidityConfig = ValidityConfig(), checkpoint: Path | None = None,
                   gan=None) -> tuple[Vocabulary, int]:
    """A vocabulary of `count` valid unique moves and the physics validations spent finding them.

    `method` is "gan" (Algorithm 2), "random" (Algorithm 1's proposals) or "uniform" (moves
    drawn uniformly over the generator's space, a baseline). `budget` caps the validations
    (default 20 per wanted move); fewer moves come back when it runs out. For the GAN,
    `checkpoint` is the file its networks and corpora are saved to, and `gan` its GanConfig
    (its seed replaced by `seed`).
    """
    if method not in METHODS:
        raise DiscoveryError(f"unknown discovery method {method!r}: use one of {', '.join(METHODS)}")
    if not isinstance(count, (int, np.integer)) or count < 1:
        raise DiscoveryError(f"move count must be a whole number of at least 1, got {count!r}")
    budget = 20 * count if budget is None else budget
    if budget < 1:
        raise DiscoveryError(f"validation budget must be at least 1, got {budget}")
    character = character if isinstance(character, Character) else load(character)
    executor = executor or InProcess()
    if method == "gan":
        result = gan_discovery(character, count, budget, executor, replace(gan or GanConfig(), seed=seed), validity,
                               progress=progress, checkpoint=checkpoint)
        corpora = result.corpora
    else:
        corpora = search(character, method, count, budget, seed, executor, validity, progress=progress)
    return vocabulary_from(character, corpora), corpora.validations
