"""The heavy work the service hands to its executor: analysis, babble and move discovery, dance-policy
training, performance.

Each function is module-level (so it pickles for a worker process), takes plain data and
returns plain data, and reports progress through `progress(stage, done, total)`.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from service import pipeline, store
from service.body import character as characters
from service.dance.beat_marks import MARK_TEMPOS, MARKS_FILE, after_a_fall, beat_marks, on_the_beat, stored_marks
from service.dance.choreography import DEFAULT_BEAM_WIDTH, choreograph, compile_search, score_tables
from service.dance.controller import ControlConfig
from service.dance.energy import space_of
from service.dance.preparation import DanceOptions, artifact_folder, prepare
from service.dance.tempos import TEMPO_CHECKS, TEMPOS_FILE, playable, stored_validity, tempo_validity
from service.dance.vocabulary import Vocabulary
from service.learning.search import InProcess, search, validate, vocabulary_from
from service.motion.babble import BabbleConfig
from service.motion.moves import ExplorationConfig, ValidityConfig
from service.music.analysis import analyze
from service.progress import Progress, silent


@dataclass(frozen=True)
class ServiceOptions:
    """The service's knobs for the pipeline; tests and benchmarks make them small."""
    babble_episodes: int = 200
    moves: int = 24
    beam_width: int = DEFAULT_BEAM_WIDTH
    seed: int = 0
    fps: float = 30.0

    def dance(self, energy: str = "calm"):
        """The pipeline's DanceOptions for these knobs (and the move space an energy dances, `energy.space_of`)."""
        return DanceOptions(babble=BabbleConfig(episodes=self.babble_episodes, seed=self.seed),
                            exploration=ExplorationConfig(count=self.moves, seed=self.seed, space=space_of(energy)),
                            beam_width=self.beam_width, fps=self.fps, seed=self.seed)


def vocabulary_folder(character, options: ServiceOptions, energy: str = "calm") -> Path:
    """Where the vocabulary a choreography of this energy dances lives: for calm, where `pipeline.prepare`
    caches the character's artifacts; for lively and bold, a folder inside the bold vocabulary's holding it
    cut down by `pipeline.limit_energy` for the open-loop clock (made by `vocabulary_ready`)."""
    folder = artifact_folder(character, options.dance(energy))
    return folder if energy == "calm" else folder / f"energy-{energy}"


def vocabulary_ready(character, options: ServiceOptions, energy: str = "calm") -> bool:
    """Whether the vocabulary of this energy is built; a bold vocabulary's cut for the energy is made here once.

    The service cuts lively and bold vocabularies for the open-loop clock, so that whichever
    controller performs a choreography it never dances a move only a trained policy holds.
    """
    folder = vocabulary_folder(character, options, energy)
    if energy == "calm" or (folder / "complete").exists():
        return (folder / "complete").exists()
    if not (folder.parent / "complete").exists():
        return False
    whole = Vocabulary.load(folder.parent)
    cut, index = pipeline.limit_energy(character, whole, folder.parent.name, energy, controller="clock")
    cut.save(folder)
    store.write_json(folder / "complete", {"energy": energy, "of": folder.parent.name,
                                           "index": [int(i) for i in index]})
    return True


def analyze_song(path: str, beats: list[float] | None = None, first_bar: float | None = None,
                 progress: Progress = silent) -> dict:
    """The song's analysis as plain data; with `beats`, on those beats (counts from `first_bar`) instead of tracked ones."""
    return analyze(path, beats=None if beats is None else np.asarray(beats, dtype=float), first_bar=first_bar).to_dict()


def build_vocabulary(character: str, options: ServiceOptions, checkpoints: str = "", energy: str = "calm",
                     progress: Progress = silent) -> dict:
    """Babble, coactivations and move discovery of a character (a built-in's name or a file), or the cached result.

    With `checkpoints` (a folder of the job in the store) the work is resumable, as
    `preparation.prepare` makes it; the folder is removed once the vocabulary is cached.
    `energy` "lively" or "bold" builds the bold vocabulary too (after the calm one).
    """
    ch = characters.load(character)
    dance = options.dance(energy)
    artifacts = prepare(ch, dance, progress, checkpoints=checkpoints or None)
    # every checked tempo's checks and beat marks now, so that no search waits for physics (they read these,
    # `tempos.stored_validity`, `beat_marks.stored_marks`); a bold job prepared the calm vocabulary on the way,
    # and its searches read its checks too
    folders = [artifacts.folder]
    if dance.exploration.space != "calm":
        folders.insert(0, artifact_folder(ch, replace(dance, exploration=replace(dance.exploration, space="calm"))))
    for folder in folders:
        vocab = Vocabulary.load(folder)
        tempo_validity(ch, vocab.moves, TEMPO_CHECKS, folder, workers=dance.babble.workers)
        beat_marks(ch, vocab.moves, vocab.own_lags, MARK_TEMPOS, folder, workers=dance.babble.workers)
    return {"vocabulary_size": len(artifacts.vocabulary), "cached": artifacts.cached, "resumed": artifacts.resumed}


def move_cuts(folder: Path, vocab: Vocabulary, tempo: float | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(standing, marking): the moves a song at `tempo` may dance by the tempo checks the vocabulary job kept
    (`tempos.playable`), and those of them its beat marks keep too (`beat_marks.on_the_beat` among them), as
    `pipeline.dance` cuts them; None (every move) for an analysis without a tempo.

    An energy's cut reads the checks and marks of the bold vocabulary it was cut from, through the
    indices its `complete` record keeps, so that what the job finishes after the cut counts too.
    """
    if tempo is None:
        return None
    marker = folder / "complete"
    made = store.read_json(marker) if marker.is_file() else {}
    if "index" in made:
        whole = Vocabulary.load(folder.parent)
        index = np.asarray(made["index"], dtype=int)
        checks = {t: v[index] for t, v in stored_validity(folder.parent, whole.moves).items()}
        beat = {t: v[index] for t, v in stored_marks(folder.parent, whole.moves, whole.own_lags).items()}
    else:
        checks = stored_validity(folder, vocab.moves)
        beat = stored_marks(folder, vocab.moves, vocab.own_lags)
    standing = playable(checks, float(tempo), vocab.holders)
    return standing, standing & on_the_beat(beat, float(tempo), vocab.holders, among=standing)


def playable_moves(folder: Path, vocab: Vocabulary, tempo: float | None) -> np.ndarray | None:
    """The moves a song at `tempo` may dance: those the tempo checks and the beat marks keep (`move_cuts`); None
    (every move) for an analysis without a tempo."""
    cuts = move_cuts(folder, vocab, tempo)
    return None if cuts is None else cuts[1]


def checks_stamp(folder: Path) -> tuple[int, int, int, int]:
    """When the tempo checks and beat marks that `move_cuts` reads for this vocabulary folder last changed
    (0: none yet).

    Caches of what a song may dance key on it, so that a search or an edit that loaded a song
    before the vocabulary job finished its checks reads them once they are there. A cut's
    checks are its bold vocabulary's, one folder up.
    """
    def stamp(f: Path) -> int:
        try:
            return f.stat().st_mtime_ns
        except OSError:
            return 0

    return (stamp(folder / TEMPOS_FILE), stamp(folder.parent / TEMPOS_FILE),
            stamp(folder / MARKS_FILE), stamp(folder.parent / MARKS_FILE))


def checkpoint_summary(checkpoints: str) -> str:
    """What a job's checkpoint folder holds, in words ("" when nothing)."""
    cp = Path(checkpoints)
    if (cp / "train" / "latest.json").exists():
        return f"training step {store.read_json(cp / 'train' / 'latest.json')['steps']}"
    if (cp / "gan.pt").exists():
        return "the GAN's networks and corpora (gan.pt)"
    if (cp / "coactivations.npz").exists():
        return "babble and coactivations"
    if (cp / "babble.npz").exists():
        return "babble"
    episodes = sum(int(np.load(p)["count"]) for p in cp.glob("babble-*.npz"))
    return f"{episodes} babble episodes" if episodes else ""


def resumed_gan(ch, checkpoint: Path, executor, validity):
    """The GAN's saved state with the runs of V+ simulated again (the checkpoint keeps moves, not runs)."""
    from service.learning.gan import load_checkpoint  # torch: loaded only by the jobs that need it

    state = load_checkpoint(checkpoint, ch)
    c = state.corpora
    runs = executor.map(validate, [(ch, m, validity) for m in c.valid])
    kept = [(m, t) for m, t in zip(c.valid, runs) if t.valid]
    c.valid, c.trajectories = [m for m, _ in kept], [t for _, t in kept]
    return state


def discover_vocabulary(character: str, method: str, count: int, budget: int, seed: int, folder: str,
                        progress: Progress = silent) -> dict:
    """Move discovery alone (`coactive moves`), saved in `folder`: moves.npy, vocabulary.json, discovery.json.

    Validation runs in this process (a worker process cannot start a pool of its own). The
    GAN checkpoints to FOLDER/gan.pt every `refresh` steps; run again with the same folder
    it goes on from there, the runs of its valid moves simulated again for their features
    (its noise state is saved, so its proposals go on as an uninterrupted run's would).
    """
    from service.learning.gan import GanConfig, gan_discovery  # torch: loaded only by the jobs that need it

    ch = characters.load(character)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    executor, validity = InProcess(), ValidityConfig()
    tick = lambda found, spent: progress("moves", found, count)  # noqa: E731
    started, resumed, replayed = time.perf_counter(), 0, 0
    if method == "gan":
        checkpoint, state = folder / "gan.pt", None
        if checkpoint.exists():
            state = resumed_gan(ch, checkpoint, executor, validity)
            resumed, replayed = state.corpora.validations, len(state.corpora.valid)
            tick(len(state.corpora.valid), state.corpora.validations)
        corpora = gan_discovery(ch, count, budget, executor, GanConfig(seed=seed), validity, progress=tick,
                                checkpoint=checkpoint, state=state).corpora
    else:
        corpora = search(ch, method, count, budget, seed, executor, validity, progress=tick)
    vocab = vocabulary_from(ch, corpora)
    vocab.save(folder)
    result = {"character": ch.name, "source_hash": ch.source_hash, "method": method, "count": count,
              "budget": budget, "found": len(vocab), "validations": corpora.validations, "seed": seed,
              "resumed_validations": resumed, "replayed_runs": replayed,
              "seconds": round(time.perf_counter() - started, 2)}
    store.write_json(folder / "discovery.json", result)
    return result


VALIDATION_LEVELS = {8: 0, 16: 1, 32: 2}  # beats of a practice score -> the curriculum level that has them


def policy_path(artifacts: Path, character, options: ServiceOptions) -> Path:
    """Where the server keeps the dance policy trained on this character's vocabulary."""
    return Path(artifacts) / "policies" / f"{vocabulary_folder(character, options).name}.pt"


def train_dance_policy(character: str, options: ServiceOptions, request: dict, folder: str, policy_out: str,
                       progress: Progress = silent) -> dict:
    """PPO on the vocabulary the service dances (`coactive train-dance`), checkpoints in FOLDER/train.

    One environment stepped in this process (DummyVecEnv: a worker process cannot start
    others). Run again with the same folder it resumes from the latest checkpoint. The
    best checkpoint is exported to `policy_out`, atomically.
    """
    from service.learning.dance_policy import (  # SB3 and torch: only training loads them
        TRAINED_BEAT_FEEDBACK,
        TrainConfig,
        export_policy,
        latest_checkpoint,
        train,
    )

    ch = characters.load(character)
    vfolder = vocabulary_folder(ch, options)
    if not (vfolder / "complete").exists():
        raise RuntimeError(f"the vocabulary of {ch.name} is not built; run a vocabulary job first")
    vocab = Vocabulary.load(vfolder)
    cp = Path(folder) / "train"
    found = latest_checkpoint(cp)
    config = TrainConfig(steps=request["steps"], workers=1, seed=request["seed"],
                         checkpoint_every=request["checkpoint_every"],
                         validation_episodes=request["validation_episodes"],
                         validation_level=VALIDATION_LEVELS[request["validation_beats"]],
                         validation_moves=request.get("validation_moves", 0),
                         control=ControlConfig(beat_feedback=TRAINED_BEAT_FEEDBACK,
                                               balance_guard=request.get("balance_guard", 0.0),
                                               balance_reflex=request.get("balance_reflex", 0.0),
                                               residual=request.get("residual", 0.0)))
    state = train(ch, vocab.moves, vocab.lag, cp, config, resume=found is not None, vocabulary_key=vfolder.name,
                  progress=lambda done, total: progress("training", done, total), move_leads=vocab.move_leads)
    best = state["best"]
    meta = {
        "character": ch.name, "source_hash": ch.source_hash, "vocabulary": vfolder.name, "moves": vocab.moves,
        "train_moves": state["train_moves"], "held_out_moves": state["held_out_moves"],
        "judged_moves": state["judged_moves"], "lead": vocab.lag,
        "control": asdict(config.control), "steps": state["steps"], "level": state["level"], "seed": config.seed,
        "workers": 1, "wall_seconds": round(state["wall_seconds"], 1), "exported_steps": best["steps"],
        "validation": state["validations"], "job": Path(folder).name,
        **({"clock_validation": state["clock_validation"]} if "clock_validation" in state else {}),
        "command": "coactive serve, Jobs.StartJob JOB_KIND_DANCE_POLICY " + " ".join(f"{k}={v}" for k, v in request.items()),
    }
    export_policy(Path(policy_out), state["best_model"], state["best_normalizer"], meta)
    return {"steps": state["steps"], "level": state["level"], "exported_steps": best["steps"],
            "validation_bas": best["bas"], "validation_falls": best["falls"],
            "resumed_steps": found[1]["steps"] if found else 0, "policy": str(policy_out),
            "wall_seconds": round(state["wall_seconds"], 1)}


_SEARCHES: dict[tuple, tuple] = {}  # per worker process: (analysis, vocabulary) -> what the beam search needs
SEARCH_NICE = 5  # a process that searches yields the cores to the server's request threads (edits) when both want them


_niced = False


def _yield_to_the_server() -> None:
    """Lower this process's priority once, if it is a worker process (never the server itself)."""
    global _niced
    if multiprocessing.parent_process() is not None and not _niced:
        os.nice(SEARCH_NICE)
        _niced = True


def recommend_moves(search: tuple) -> list[int]:
    """The beam search of a recommend: (analysis file, vocabulary folder, beam width, seed, locked counts, term
    weights, liked transitions [(prev, move, liking)], search order) -> one move per count, the locked counts
    (count -> move) kept.

    Runs on the executor's long-lived processes (`Executor.map`), so the search holds their
    GIL and not the server's; each process loads a song's analysis and a vocabulary once, and
    builds their unit-weight score tables once, which each animator's weights then only scale.
    """
    return search_moves(search)


def search_moves(search: tuple, per_count: np.ndarray | None = None, rechosen: int | None = None,
                 marks: bool = True) -> list[int]:
    """`recommend_moves`, with each count's allowed moves (P, Q) where `per_count` is given (`steadying`): the
    count `rechosen` anew after a fall may then take any move the tempo checks leave (`beat_marks.after_a_fall`).
    Without `marks`, every count may (`pipeline.perform_dance`'s `unmarked`)."""
    analysis_path, vocabulary, beam_width, seed, locked, weights, liked, order = search
    key = (analysis_path, vocabulary, checks_stamp(Path(vocabulary)))
    if key not in _SEARCHES:
        _yield_to_the_server()
        if len(_SEARCHES) >= 32:
            _SEARCHES.clear()
        analysis, vocab = store.read_json(analysis_path), Vocabulary.load(Path(vocabulary))
        melody, segments = np.asarray(analysis["count_melody"]), np.asarray(analysis["count_segments"])
        _SEARCHES[key] = (melody, segments, vocab.features, vocab.graph, score_tables(melody, segments, vocab.features),
                          move_cuts(Path(vocabulary), vocab, analysis.get("tempo")) or (None, None))
    melody, segments, features, graph, tables, (standing, allowed) = _SEARCHES[key]
    if not marks:
        allowed, rechosen = standing, None
    liking = None
    if liked:
        liking = np.zeros((len(features), len(features)))
        for a, b, v in liked:
            liking[a, b] = v
    if per_count is not None:
        if allowed is not None and rechosen is not None:
            allowed = after_a_fall(standing, allowed, len(per_count), rechosen)
        allowed = per_count if allowed is None else per_count & allowed
    chor = choreograph(melody, segments, features, graph, beam_width=beam_width, locked=locked, seed=seed,
                       weights=weights, liking=liking, order=order, tables=tables, allowed=allowed)
    return [int(m) for m in chor.moves]


def perform_dance(character: str, options: ServiceOptions, song_path: str, analysis: dict, moves: list[int],
                  out: str, policy: str = "", controller: str = "auto", energy: str = "calm",
                  search: tuple | None = None, retries: int = 0, progress: Progress = silent) -> dict:
    """`pipeline.perform_dance` on the service's vocabulary of the character: the clip to `out`, the report back.

    `policy` is the server's trained policy file for this vocabulary ("" for none: `auto`
    then looks for the committed one); `controller` is "auto", "policy" or "clock", as
    `coactive dance --controller` takes it. `energy` is the choreography's, which names its vocabulary.
    With `search` (`recommend_moves`'s, its locked counts the animator's) and `retries`, a count
    the body falls in is chosen anew by that search, the animator's locks kept (`steadying`), and
    a dance that still falls is searched again without the beat marks' cut where they left a move
    out (`pipeline.perform_dance`'s `unmarked`).
    """
    ch = characters.load(character)
    folder = vocabulary_folder(ch, options, energy)
    if not (folder / "complete").exists():
        raise RuntimeError(f"the {energy} vocabulary of {character} is not built; start a vocabulary job first")
    vocab = Vocabulary.load(folder)
    cuts = move_cuts(folder, vocab, analysis.get("tempo"))
    marked = cuts is not None and bool((cuts[0] & ~cuts[1]).any())  # the marks left a move out
    rechoose, unmarked, fixed = None, None, ()
    if search is not None and retries:
        fixed = set(search[4])

        def rechoose(locked: dict[int, int], allowed: np.ndarray) -> list[int]:
            return search_moves((*search[:4], {**locked, **search[4]}, *search[5:]), allowed, rechosen=len(locked))

        def unmarked(locked: dict[int, int], allowed: np.ndarray) -> list[int]:
            return search_moves((*search[:4], {**locked, **search[4]}, *search[5:]), allowed, marks=False)

    report, _ = pipeline.perform_dance(ch, vocab, folder.name, analysis, moves, song_path, out,
                                       controller, policy or None, fps=options.fps, progress=progress, energy=energy,
                                       rechoose=rechoose, retries=retries, fixed=fixed,
                                       unmarked=unmarked if marked else None)
    if cuts is not None:  # what the search left out, as `pipeline.dance` reports it
        standing, marking = cuts
        report.tempo_left_out = [int(i) for i in np.flatnonzero(~standing)]
        report.beat_left_out = [int(i) for i in np.flatnonzero(standing & ~marking)]
    return report.to_dict()


def warm_search(_: int = 0) -> int:
    """Ready a search process: the compiled search loaded, so the first Recommend does not wait for it."""
    compile_search()
    return os.getpid()


def gait_selection(request: dict):
    """The control space a gait job's parameters ask for (`coactive walk`'s flags, as fields)."""
    from service.motion.gait import DEFAULT_SPARSITY, Selection

    if request.get("joint_space"):
        return Selection("joints")
    if request.get("coactivations"):
        return Selection("manual", indices=tuple(request["coactivations"]))
    if request.get("random_k"):
        return Selection("random", k=request["random_k"], seed=request.get("selection_seed", 0))
    if request.get("auto_k"):
        return Selection("auto", k=request["auto_k"], sparsity=request.get("sparsity") or DEFAULT_SPARSITY)
    return Selection("top", k=request.get("top_k") or 4)


def walk_gait(character: str, options: ServiceOptions, request: dict, folder: str,
              progress: Progress = silent) -> dict:
    """A gait job: `coactive walk`'s job (`walking.walk`), its clip and report written into FOLDER.

    The control space comes from the babble the service's vocabularies use (its --babble-episodes
    and seed), along the request's preferred axis. The gait policy is reused from the committed ones or the store's cache when one
    matches, or trained (and cached, so the next job with the same settings plays it at once).
    """
    from service.learning.walking import GAITS, train_budget, walk  # SB3 and torch: only gait jobs load them

    Path(folder).mkdir(parents=True, exist_ok=True)
    report = walk(characters.load(character), request["speed"], Path(folder) / "gait.usda", gait_selection(request),
                  seconds=request["seconds"], train=train_budget(request["steps"], request["seed"]),
                  babble=replace(options.dance().babble, preferred_axis=request.get("preferred_axis", "character")),
                  progress=progress, alternate=tuple(request.get("alternate", ())) or None,
                  alternation_weight=request.get("alternation_weight"), clock_hz=request.get("clock_hz"),
                  max_joint_velocity=request.get("max_joint_velocity"),
                  velocity_tolerance=request.get("velocity_tolerance"),
                  start_from=GAITS / request["start_from"] if request.get("start_from") else None,
                  pattern={t["coactivation"]: (t["amplitude"], t["phase"]) for t in request.get("pattern", [])} or None,
                  command="coactive serve, Jobs.StartJob JOB_KIND_GAIT " + " ".join(f"{k}={v}" for k, v in request.items()))
    return report.to_dict()
