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
from service.dance.controller import committed_policy
from service.dance.energy import EnergyError, combine, judging_policy, space_of
from service.dance.vocabulary import Vocabulary
from service.learning.gan import GanConfig, gan_discovery
from service.learning.search import DiscoveryError, Found, InProcess, search, vocabulary_from
from service.motion.moves import ValidityConfig

METHODS = ("gan", "random", "uniform")


def discover_moves(character: Character | str | os.PathLike, method: str = "gan", count: int = 24, seed: int = 0,
                   executor=None, progress: Found | None = None, budget: int | None = None,
                   validity: ValidityConfig = ValidityConfig(), checkpoint: Path | None = None,
                   gan=None, energy: str = "calm") -> tuple[Vocabulary, int]:
    """A vocabulary of `count` valid unique moves and the physics validations spent finding them.

    `method` is "gan" (Algorithm 2), "random" (Algorithm 1's proposals) or "uniform" (moves
    drawn uniformly over the generator's space, a baseline). `budget` caps the validations
    (default 20 per wanted move); fewer moves come back when it runs out. For the GAN,
    `checkpoint` is the file its networks and corpora are saved to, and `gan` its GanConfig
    (its seed replaced by `seed`).

    `energy` lively or bold makes the bold vocabulary the same way: the calm moves first (as
    for calm), then `count` more by the same method in the bold move space, each validated by
    the controller that will dance it (`energy.judge_move`; the GAN's checkpoint for them is
    `gan-bold.pt` beside `checkpoint`), labelled and cut as `energy.combine` does.
    """
    try:
        space = space_of(energy)
    except EnergyError as e:
        raise DiscoveryError(str(e)) from None
    if method not in METHODS:
        raise DiscoveryError(f"unknown discovery method {method!r}: use one of {', '.join(METHODS)}")
    if not isinstance(count, (int, np.integer)) or count < 1:
        raise DiscoveryError(f"move count must be a whole number of at least 1, got {count!r}")
    budget = 20 * count if budget is None else budget
    if budget < 1:
        raise DiscoveryError(f"validation budget must be at least 1, got {budget}")
    character = character if isinstance(character, Character) else load(character)
    executor = executor or InProcess()
    if space == "bold":
        calm, spent = discover_moves(character, method, count, seed, executor, progress, budget, validity, checkpoint,
                                     gan)
        policy, digest = judging_policy(character)
        path = committed_policy(character)
        judge = (str(path) if path is not None else None, calm.lag)
        if method == "gan":
            bold_checkpoint = None if checkpoint is None else Path(checkpoint).with_name("gan-bold.pt")
            corpora = gan_discovery(character, count, budget, executor,
                                    replace(gan or GanConfig(), seed=seed, space="bold"), validity, progress=progress,
                                    checkpoint=bold_checkpoint, judge=judge, known=list(calm.moves)).corpora
        else:
            corpora = search(character, method, count, budget, seed, executor, validity, progress=progress,
                             space="bold", judge=judge, known=list(calm.moves))
        vocab = combine(character, calm, corpora.valid, corpora.trajectories, corpora.validations, (policy, digest))
        return vocab, spent + corpora.validations
    if method == "gan":
        result = gan_discovery(character, count, budget, executor, replace(gan or GanConfig(), seed=seed), validity,
                               progress=progress, checkpoint=checkpoint)
        corpora = result.corpora
    else:
        corpora = search(character, method, count, budget, seed, executor, validity, progress=progress)
    return vocabulary_from(character, corpora), corpora.validations
