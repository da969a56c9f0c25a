"""A character's babble corpus, coactivations and move vocabulary, built once and cached.

`prepare` is the one way to get them, for the dance, the gallery, training and the
service's vocabulary jobs; with a checkpoint folder it saves the babble every
`CHECKPOINT_EPISODES` episodes and each finished stage, and resumes from them.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from service import store
from service.body.character import Character
from service.dance.choreography import DEFAULT_BEAM_WIDTH
from service.dance.energy import JUDGE_RULE, bold_vocabulary, judging_policy
from service.dance.steadying import RETRIES
from service.dance.vocabulary import Vocabulary, build_vocabulary
from service.motion.babble import BabbleConfig, BabbleCorpus, babble, corpus_from_episodes, run_episodes
from service.motion.coactivation import Coactivations, coactivations
from service.motion.moves import BASES, MOVE_SPACES, ExplorationConfig
from service.progress import Progress, Timings, counter, silent

CHECKPOINT_EPISODES = 16  # babble episodes between two checkpoints of a resumable preparation


@dataclass(frozen=True)
class DanceOptions:
    """The knobs of a dance: babble and exploration (which key the cache), beam width, frame rate, seed,
    how many counts a dance that falls may choose anew (`steadying`), and whether the moves that mark the beat
    poorly at the song's tempo are left out (`beat_marks`; off, every move the tempo checks leave is danced)."""

    babble: BabbleConfig = BabbleConfig()
    exploration: ExplorationConfig = ExplorationConfig()
    beam_width: int = DEFAULT_BEAM_WIDTH
    fps: float = 30.0
    seed: int = 0
    fall_retries: int = RETRIES
    beat_marks: bool = True


@dataclass
class Artifacts:
    """What `prepare` gives: the corpus, its coactivations, the vocabulary, and where they are cached."""

    corpus: BabbleCorpus
    coactivations: Coactivations
    vocabulary: Vocabulary
    cached: bool
    folder: Path
    resumed: dict = field(default_factory=dict)  # what came from checkpoints, when prepared with them


def artifact_folder(character: Character, options: DanceOptions = DanceOptions()) -> Path:
    """Where a character's artifacts for these options live: a new folder whenever the file or options change.

    The worker count is left out: babble and the lags come out the same on any number of workers. The
    calm space is left out too, so today's vocabularies keep their folders (and the policies trained on
    them their keys); a bold vocabulary's key holds the hash of the policy that judged its moves, the
    judge's rule (`energy.JUDGE_RULE`) and the move space's definition, so a changed space explores anew.
    """
    babble_key = {k: v for k, v in asdict(options.babble).items() if k != "workers"}
    exploration = asdict(options.exploration)
    if exploration["basis"] == "joint":  # per-DOF moves keep the folders they had before the basis was an option
        del exploration["basis"], exploration["coactivations"]
    if exploration["space"] == "calm":
        del exploration["space"]
        return store.entry("characters", character.name, store.key(character.source_hash, babble_key, exploration))
    return store.entry("characters", character.name,
                       store.key(character.source_hash, babble_key, exploration, judging_policy(character)[1],
                                 JUDGE_RULE, asdict(MOVE_SPACES[options.exploration.space])))


def is_prepared(character: Character, options: DanceOptions = DanceOptions()) -> bool:
    """Whether `prepare` would answer from the cache."""
    return (artifact_folder(character, options) / "complete").exists()


def prepare(character: Character, options: DanceOptions = DanceOptions(), progress: Progress = silent,
            timings: Timings | None = None, checkpoints: str | os.PathLike | None = None) -> Artifacts:
    """Babble corpus, coactivations and move vocabulary of a character, from the cache when they exist.

    Parameters
    ----------
    character : Character
        The body to prepare.
    options : DanceOptions
        Babble and exploration settings; they key the cache. A bold exploration space prepares the
        calm artifacts first, then adds the bold moves (`energy.bold_vocabulary`).
    progress : Progress
        Called with ("babble", episodes done, total) and ("moves", moves found, count).
    timings : Timings, optional
        Gets the seconds of the "babble" and "vocabulary" stages.
    checkpoints : path, optional
        A folder for resumable work: run again with the same folder, what is saved there is
        skipped; it is removed once the artifacts are in the cache.

    Returns
    -------
    Artifacts
    """
    timings = timings or Timings()
    check_basis(options.exploration, character.dof_count)
    folder = artifact_folder(character, options)
    if (folder / "complete").exists():
        return Artifacts(BabbleCorpus.load(folder / "babble.npz"), Coactivations.load(folder / "coactivations.npz"),
                         Vocabulary.load(folder), True, folder)
    if options.exploration.space != "calm":
        calm = prepare(character, replace(options, exploration=replace(options.exploration, space="calm")), progress,
                       timings, checkpoints)
        with timings.stage("bold vocabulary"):
            vocab = bold_vocabulary(character, calm.vocabulary, options.exploration,
                                    progress=counter(progress, "bold moves", options.exploration.count),
                                    workers=options.babble.workers,
                                    coactivations=calm.coactivations.matrix(
                                        min(options.exploration.coactivations, len(calm.coactivations.singular_values))))
        save_artifacts(folder, character, options, calm.corpus, calm.coactivations, vocab)
        return Artifacts(calm.corpus, calm.coactivations, vocab, False, folder, calm.resumed)
    folder.mkdir(parents=True, exist_ok=True)
    resumed: dict = {}
    cp = None if checkpoints is None else _checkpoint_folder(Path(checkpoints), folder)
    with timings.stage("babble"):
        if cp is None:
            corpus = babble(character, options.babble, counter(progress, "babble", options.babble.episodes))
            coacts = coactivations(corpus.poses)
        else:
            corpus, resumed = checkpointed_babble(character, options.babble, cp, progress)
            coacts, reused = _checkpointed_coactivations(corpus, cp / "coactivations.npz")
            if reused:
                resumed["coactivations"] = True
    with timings.stage("vocabulary"):
        vocab = build_vocabulary(character, options.exploration,
                                 progress=counter(progress, "moves", options.exploration.count),
                                 workers=options.babble.workers, basis=exploration_basis(options.exploration, coacts))
    save_artifacts(folder, character, options, corpus, coacts, vocab)
    if cp is not None:
        shutil.rmtree(cp, ignore_errors=True)
    return Artifacts(corpus, coacts, vocab, False, folder, resumed)


def exploration_basis(exploration: ExplorationConfig, coacts: Coactivations) -> np.ndarray | None:
    """C(k) of the babble when the moves are to be drawn in the coactivation basis, else None.

    Raises ValueError for an unknown basis or a k the character's DOFs cannot give.
    """
    check_basis(exploration, len(coacts.singular_values))
    return None if exploration.basis == "joint" else coacts.matrix(exploration.coactivations)


def check_basis(exploration: ExplorationConfig, dofs: int) -> None:
    """Raise ValueError for an unknown move basis, or a coactivation count outside 1..dofs."""
    if exploration.basis not in BASES:
        raise ValueError(f"unknown move basis {exploration.basis!r}: use one of {', '.join(BASES)}")
    if exploration.basis == "coactivation" and not 1 <= exploration.coactivations <= dofs:
        raise ValueError(f"the coactivation basis takes 1 to {dofs} coactivations for this character "
                         f"(one per DOF at most), got {exploration.coactivations}")


def save_artifacts(folder: Path, character: Character, options: DanceOptions, corpus: BabbleCorpus,
                   coacts: Coactivations, vocab: Vocabulary) -> None:
    """Write a character's artifacts into its folder, the `complete` marker last, so a cache hit is always whole."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, obj in (("babble.npz", corpus), ("coactivations.npz", coacts)):
        with store.atomic_path(folder / name) as tmp:
            obj.save(tmp)
    vocab.save(folder)
    store.write_json(folder / "complete", {"character": character.name, "hash": character.source_hash,
                                           "babble": asdict(options.babble),
                                           "exploration": asdict(options.exploration)})


def _checkpoint_folder(cp: Path, artifacts: Path) -> Path:
    """The checkpoint folder, emptied when it holds checkpoints of other options or another character file."""
    mark = cp / "for.json"
    if cp.exists() and (not mark.exists() or store.read_json(mark) != {"artifacts": str(artifacts)}):
        shutil.rmtree(cp)
    if not mark.exists():
        store.write_json(mark, {"artifacts": str(artifacts)})
    return cp


def _checkpointed_coactivations(corpus: BabbleCorpus, path: Path) -> tuple[Coactivations, bool]:
    """The corpus's coactivations, from `path` when saved there (True), else computed and saved (False)."""
    if path.exists():
        return Coactivations.load(path), True
    coacts = coactivations(corpus.poses)
    with store.atomic_path(path) as tmp:
        coacts.save(tmp)
    return coacts, False


def checkpointed_babble(character: Character, config: BabbleConfig, cp: Path, progress: Progress = silent,
                        chunk: int = CHECKPOINT_EPISODES) -> tuple[BabbleCorpus, dict]:
    """The babble corpus, from the checkpoint when whole, else run chunk by chunk, each chunk saved as it ends.

    Returns the corpus and what came from checkpoints. Episodes are seeded by (seed, index),
    so a resumed corpus is the corpus of an uninterrupted run.
    """
    whole = cp / "babble.npz"
    if whole.exists():
        progress("babble", config.episodes, config.episodes)
        return BabbleCorpus.load(whole), {"babble_episodes": config.episodes, "babble_run": 0}
    chunks = {cp / f"babble-{a:06d}.npz": range(a, min(config.episodes, a + chunk))
              for a in range(0, config.episodes, chunk)}
    results, skipped, ran = [], 0, 0
    for path, episodes in chunks.items():
        if path.exists():
            results += _load_episodes(path)
            skipped += len(episodes)
    if skipped:
        progress("babble", skipped, config.episodes)
    t0 = time.perf_counter()
    for path, episodes in chunks.items():
        if not path.exists():
            part = run_episodes(character, config, episodes)
            _save_episodes(path, part)
            results += part
            ran += len(episodes)
            progress("babble", skipped + ran, config.episodes)
    corpus = corpus_from_episodes(character, config, results, time.perf_counter() - t0)
    with store.atomic_path(whole) as tmp:
        corpus.save(tmp)
    for path in cp.glob("babble-*.npz"):
        path.unlink()
    return corpus, {"babble_episodes": skipped, "babble_run": ran}


def _save_episodes(path: Path, part: list) -> None:
    kept = [p for _, p, _ in part if p is not None]
    with store.atomic_path(path) as tmp:
        np.savez(tmp, count=len(part), episode=[e for e, _, _ in part], steps=[s for *_, s in part],
                 length=[-1 if p is None else len(p) for _, p, _ in part],
                 poses=np.concatenate(kept) if kept else np.zeros((0, 0)))


def _load_episodes(path: Path) -> list:
    z = np.load(path)
    out, at = [], 0
    for e, s, n in zip(z["episode"], z["steps"], z["length"]):
        out.append((int(e), None if n < 0 else z["poses"][at:at + n], int(s)))
        at += max(0, int(n))
    return out
