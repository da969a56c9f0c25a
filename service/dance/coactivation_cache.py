"""A character's babble coactivations on their own, for gaits, cached beside the dance's artifacts.

Gaits need the babble's coactivations, not the minutes of move exploration a dance's
`prepare` adds; `prepared_coactivations` gives them from a prepared dance's folder when
one with this babble exists, else from their own cache entry.
"""

from __future__ import annotations

from dataclasses import asdict

from service import store
from service.body.character import Character
from service.motion.babble import BabbleConfig, babble
from service.motion.coactivation import Coactivations, coactivations
from service.progress import Progress, counter, silent


def prepared_coactivations(character: Character, babble_config: BabbleConfig = BabbleConfig(),
                           progress: Progress = silent) -> tuple[Coactivations, bool]:
    """The coactivations of a character's babble, without the move vocabulary; (coactivations, cached).

    Gaits need only the babble's coactivations, not the minutes of move exploration: they
    come from a prepared dance's folder when one with this babble exists (any
    exploration), else from their own cache entry, else from a fresh babble saved there.
    They are the same rows `coactive coactivations` numbers for the same babble settings.
    """
    babble_key = {k: v for k, v in asdict(babble_config).items() if k != "workers"}
    for done in sorted(store.home().glob(f"characters/{character.name}-*/complete")):
        info = store.read_json(done)
        if info.get("hash") == character.source_hash and \
                {k: v for k, v in info.get("babble", {}).items() if k != "workers"} == babble_key:
            return Coactivations.load(done.parent / "coactivations.npz"), True
    folder = store.entry("coactivations", character.name, store.key(character.source_hash, babble_key))
    path = folder / "coactivations.npz"
    if path.exists():
        return Coactivations.load(path), True
    corpus = babble(character, babble_config, counter(progress, "babble", babble_config.episodes))
    coacts = coactivations(corpus.poses)
    folder.mkdir(parents=True, exist_ok=True)
    with store.atomic_path(path) as tmp:
        coacts.save(tmp)
    return coacts, False
