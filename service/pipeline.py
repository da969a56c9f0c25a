"""The main job: a song and a character in, a USD dance clip with its report out.

`dance` is what `coactive dance` runs: analyse the song, prepare the character, search
the choreography, then `perform_dance`. The server's Perform calls `perform_dance` on a
choreography it already holds, so the CLI, the service and the batch client write one
`DanceReport` from one code path.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from exporters.usd import Clip, write_clip
from service.body import character as character_files
from service.body.character import Character
from service.dance.beat_marks import after_a_fall, beat_marks, on_the_beat
from service.dance.choreography import choreograph, score_choreography
from service.dance.controller import ControllerError, choose_controller, perform_with_policy
from service.dance.energy import EnergyError, check_energy, energy_vocabulary, retier, space_of
from service.dance.evaluation import evaluate
from service.dance.performance import Performance, perform
from service.dance.preparation import DanceOptions, check_basis, prepare
from service.dance.steadying import RETRIES, sounding_starts, steady
from service.dance.tempos import bracket, playable, tempo_validity
from service.dance.vocabulary import Vocabulary, VocabularyError, load_saved
from service.music.analysis import analyze
from service.progress import Progress, Timings, counter, silent
from service.seeing.plots import plot_profile
from service.seeing.preview import PreviewError, check_preview_path, check_size, write_preview
from service.store import write_json

BAS_SIGMA = 0.05  # seconds: the Beat Alignment Score's tolerance in every report


class DanceError(RuntimeError):
    """A dance that cannot be made; the message names the problem and what to do."""


@dataclass
class DanceReport:
    """What a dance did, as the CLI writes OUT.json and the service's Perform answers it.

    Times are in seconds. `eight_counts` has one entry per count (index, start, end, move,
    lead); `choreography` the moves with their score terms; `policy` the trained policy's
    provenance when one danced. `evaluation` is `evaluation.evaluate` of the dance and its
    performance, the one measure the service and the benchmarks read too; its
    `beat_alignment` is `beat_alignment_score`, kept at the top level for the readers that
    came before it. `choreography_id` and `version` name the stored choreography a service
    performance came from (None from the CLI). `energy` is the energy the vocabulary was
    limited to, `tiers` the eight-counts danced per energy tier. `rechosen` holds each count
    chosen anew because the dance fell there (`steadying.Rechoice`: count, the move danced there,
    when the body fell and why), in order; `eight_counts` and `choreography` are the dance as delivered;
    `searched_without_marks` whether it was searched again without the beat marks' cut because it fell
    with it (`perform_dance`).
    """

    song: str  # the song file's name
    character: str
    character_warnings: list[str]
    tempo: float
    duration: float
    beats: list[float]
    eight_counts: list[dict]
    choreography: dict
    fell: bool
    fall_time: float | None
    fall_reason: str
    beat_alignment_score: float
    beat_alignment_sigma: float
    lag_compensation: float
    controller: str
    policy: dict | None
    vocabulary_size: int
    artifacts_cached: bool
    beat_source: str  # "learned tracker" or "rule-based tracker" (", tempo hint N BPM"), or "file" (the animator's)
    uncovered: list[dict]  # stretches of music no eight-count covers: start, end, why
    danced: dict  # start, end (s): where the moves play at full amplitude, pickup and tail beats included
    frames: int
    fps: float
    evaluation: dict  # distinct moves, longest repeat, section consistency, beat alignment, speed-melody correlation
    choreography_id: str | None = None
    version: int | None = None
    energy: str = "calm"  # the energy the choreography was limited to (its tier and the calmer ones)
    tiers: dict[str, int] = field(default_factory=dict)  # moves danced per energy tier
    tempo_left_out: list[int] = field(default_factory=list)  # moves the song's tempo topples, left out (`tempos`)
    # moves that mark the beat poorly at the song's tempo, left out of the search but for a count chosen anew
    # after a fall (`beat_marks`)
    beat_left_out: list[int] = field(default_factory=list)
    rechosen: list[dict] = field(default_factory=list)  # counts chosen anew where the dance fell (`steadying`)
    # the dance fell despite its retries with the beat marks' cut, and the one delivered was searched without it
    searched_without_marks: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready plain data."""
        return asdict(self)


def _check_output(out: Path) -> None:
    if out.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise DanceError(f"output {out} must end in .usda, .usdc or .usd")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise DanceError(f"cannot write {out}: folder {folder} does not exist (create it or choose another -o)")
    if not os.access(folder, os.W_OK):
        raise DanceError(f"cannot write {out}: folder {folder} is not writable (choose another -o)")


def _check_preview(path, fps: float, size: tuple[int, int]) -> Path:
    try:
        check_size(size)
        if not (np.isfinite(fps) and fps > 0):
            raise PreviewError(f"preview fps must be positive, got {fps}")
        return check_preview_path(path)
    except PreviewError as e:
        raise DanceError(str(e)) from None


def perform_dance(character: Character, vocabulary: Vocabulary, vocabulary_key: str, analysis: dict, moves,
                  song: str | os.PathLike, out: str | os.PathLike, controller: str = "auto",
                  policy: str | os.PathLike | None = None, fps: float = 30.0, progress: Progress = silent,
                  timings: Timings | None = None, cached: bool = True, energy: str = "calm",
                  rechoose=None, retries: int = RETRIES, fixed=(), unmarked=None) -> tuple[DanceReport, Performance]:
    """Play one move per eight-count in physics, write the USD clip to `out`, and report.

    Parameters
    ----------
    character : Character
    vocabulary : Vocabulary
        The moves the choreography indexes.
    vocabulary_key : str
        The vocabulary's cache key; a policy dances it only if it practised the same.
    analysis : dict
        The song's `MusicAnalysis.to_dict()`.
    moves : sequence of int
        One move per eight-count.
    song : path
        The audio the clip references.
    out : path
        The .usda/.usdc/.usd file to write.
    controller : {"auto", "policy", "clock"}
        As `controller.choose_controller` takes it; `policy` names a policy file instead of the committed one.
    fps : float
        Frames per second of the clip.
    progress : Progress
        Gets ("performance", seconds danced so far, song duration).
    timings : Timings, optional
        Gets the seconds of the "performance" and "export" stages.
    cached : bool
        Whether the vocabulary came from the cache (reported as `artifacts_cached`).
    energy : str
        The energy the vocabulary was limited to (`energy.energy_vocabulary`), reported as it is.
    rechoose : callable, optional
        rechoose(locked, allowed) searches the choreography again (`steadying.steady`): where
        it is given and the body falls, the count it fell in is chosen anew and danced again,
        up to `retries` times. None dances `moves` as they are.
    retries : int
        The most counts chosen anew.
    fixed : collection of int
        Counts never chosen anew (the animator's locks), which `rechoose` keeps.
    unmarked : callable, optional
        As `rechoose`, a search without the beat marks' cut (`beat_marks`: the tempo checks'
        only). Where the body still falls after the retries, the choreography is searched so
        from the start (the animator's locks kept) and steadied the same way, and the dance
        that stayed up longer is delivered (`searched_without_marks` says which): the marks
        choose moves for the beat, and must not cost a fall that the moves they leave out
        would have spared.

    Returns
    -------
    DanceReport, Performance
        DanceError, before anything is danced, when the open-loop clock would dance a move only
        the trained policy holds.
    """
    timings = timings or Timings()
    beats, eight_counts = np.asarray(analysis["beats"]), np.asarray(analysis["eight_counts"])
    duration = float(analysis["duration"])
    moves = [int(m) for m in moves]
    try:
        name, chosen = choose_controller(character, vocabulary_key, controller,
                                         path=Path(policy) if policy else None, judged_with=vocabulary.judged_with)
    except ControllerError as e:
        raise DanceError(str(e)) from None
    holders = vocabulary.holders or ["clock"] * len(vocabulary)
    held = sorted({m for m in moves if holders[m] != "clock"})
    if chosen is None and held:
        raise DanceError(f"moves {', '.join(map(str, held))} are held only by the trained policy, and the open-loop "
                         "clock would dance them; dance with --controller policy or choose them out")
    tiers = vocabulary.tiers or ["calm"] * len(vocabulary)
    clock_holds = np.array([h == "clock" or chosen is not None for h in holders], dtype=bool)

    def choose_again(locked: dict[int, int], allowed: np.ndarray) -> list[int]:
        return rechoose(locked, allowed & clock_holds)  # the clock is never given a move only the policy holds

    def play(danced: list[int], until_fall: bool) -> Performance:
        score = vocabulary.score(beats, analysis["count_beats"], danced, duration)
        played = counter(progress, "performance", duration)
        if chosen is None:
            return perform(character, score, lead=vocabulary.lag, fps=fps, progress=played, until_fall=until_fall)
        return perform_with_policy(character, score, chosen, lead=vocabulary.lag, fps=fps, progress=played,
                                   until_fall=until_fall)

    def choose_unmarked(locked: dict[int, int], allowed: np.ndarray) -> list[int]:
        return unmarked(locked, allowed & clock_holds)

    with timings.stage("performance"):
        starts = sounding_starts(vocabulary.score(beats, analysis["count_beats"], moves, duration), vocabulary.lag)
        moves, perf, rechosen = steady(moves, play, starts, None if rechoose is None else choose_again,
                                       len(vocabulary), retries, fixed)
        without_marks = False
        if perf.fell and unmarked is not None and rechoose is not None and retries:
            searched = [int(m) for m in choose_unmarked({}, np.ones((len(moves), len(vocabulary)), dtype=bool))]
            if searched != moves:
                again, perf_again, rechosen_again = steady(searched, play, starts, choose_unmarked, len(vocabulary),
                                                           retries, fixed)
                if not perf_again.fell or perf_again.fall_time > perf.fall_time:
                    moves, perf, rechosen, without_marks = again, perf_again, rechosen_again, True
    score = vocabulary.score(beats, analysis["count_beats"], moves, duration)
    measured = evaluate(moves, analysis["count_segments"], analysis["count_melody"], eight_counts, beats,
                        perf.speed_times, perf.body_speed, sigma=BAS_SIGMA)
    counts = [{"index": i, "start": float(s), "end": float(e), "move": m, "lead": vocabulary.lag + float(lead)}
              for i, ((s, e), m, lead) in enumerate(zip(eight_counts, moves, score.leads))]
    chor = score_choreography(moves, analysis["count_melody"], analysis["count_segments"], vocabulary.features)
    with timings.stage("export"):
        clip = Clip(fps=perf.fps, link_names=[link.name for link in character.links], positions=perf.link_positions,
                    orientations=perf.link_orientations)
        write_clip(out, character, clip, audio_path=song,
                   layer_data={"choreography": counts, "tempo": float(analysis["tempo"]), "fell": perf.fell})
    report = DanceReport(
        song=Path(song).name, character=character.name, character_warnings=list(character.warnings),
        tempo=float(analysis["tempo"]), duration=duration, beats=[float(b) for b in beats], eight_counts=counts,
        choreography=chor.to_dict(), fell=perf.fell, fall_time=perf.fall_time, fall_reason=perf.fall_reason,
        beat_alignment_score=measured.beat_alignment, beat_alignment_sigma=BAS_SIGMA, lag_compensation=vocabulary.lag,
        controller=name, policy=None if chosen is None else
        {k: chosen.meta.get(k) for k in ("job", "steps", "exported_steps", "vocabulary")},
        vocabulary_size=len(vocabulary), artifacts_cached=cached, frames=len(perf.frame_times), fps=perf.fps,
        evaluation=measured.to_dict(),
        beat_source=analysis.get("beat_source", "learned tracker"), uncovered=list(analysis.get("uncovered", [])),
        danced=dict(zip(("start", "end"), (round(t, 3) for t in score.dance_span()))),
        timings={k: round(v, 3) for k, v in timings.stages.items()},
        energy=energy, tiers={t: sum(tiers[m] == t for m in moves) for t in ("calm", "lively", "bold")},
        rechosen=[r.to_dict() for r in rechosen], searched_without_marks=without_marks,
    )
    return report, perf


def limit_energy(character: Character, vocabulary: Vocabulary, vocabulary_key: str, energy: str,
                 controller: str = "auto", policy: str | os.PathLike | None = None) -> tuple[Vocabulary, np.ndarray]:
    """The vocabulary a choreography of this energy may use, and its moves' indices in `vocabulary`.

    The controller that will dance is chosen first (`controller.choose_controller`, as
    `perform_dance` chooses it), so that a move only the trained policy holds is left out
    whenever the open-loop clock will dance; the tiers are today's rule's (`energy.retier`).
    The CLI and the service cut their vocabularies here.
    """
    try:
        _, chosen = choose_controller(character, vocabulary_key, controller, path=Path(policy) if policy else None,
                                      judged_with=vocabulary.judged_with)
        return energy_vocabulary(retier(character, vocabulary), energy, clock=chosen is None)
    except (ControllerError, EnergyError) as e:
        raise DanceError(str(e)) from None


def dance(song: str | os.PathLike, character: str | os.PathLike = "salamander", out: str | os.PathLike = "out/dance.usda",
          options: DanceOptions = DanceOptions(), progress: Progress = silent, preview: str | os.PathLike | None = None,
          preview_fps: float = 30.0, preview_size: tuple[int, int] = (640, 360), controller: str = "auto",
          vocabulary: str | os.PathLike | None = None, tempo: float | None = None,
          beats=None, energy: str = "calm") -> DanceReport:
    """Make the dance and write OUT.usda, OUT.json and OUT.png, and the video `preview` if given.

    Parameters
    ----------
    song : path
        wav, flac, ogg or mp3.
    character : str or path
        A built-in character's name or a character file (.json, .urdf, .xml, .mjcf).
    out : path
        The USD clip; the report and the picture go beside it.
    options : DanceOptions
        Babble, exploration, beam width, frame rate and seed.
    progress : Progress
        Called as each stage advances.
    preview : path, optional
        An .mp4 to render the dance into, with the song.
    preview_fps, preview_size
        The video's frame rate and (width, height).
    controller : {"auto", "policy", "clock"}
        Which controller dances (see `controller.choose_controller`).
    vocabulary : path, optional
        A folder saved by `coactive moves`, danced instead of the cached vocabulary.
    tempo : float, optional
        A tempo hint (BPM) for the beat tracker.
    beats : array of float, optional
        Beat times (s) to dance to instead of tracked ones.
    energy : {"calm", "lively", "bold"}
        The liveliest tier of moves the choreography may use (`energy.energy_vocabulary`): calm
        dances today's vocabulary; lively and bold the character's bold vocabulary (built on
        first use), cut down to their tiers and, when the clock dances, to the moves it holds.

    Returns
    -------
    DanceReport
        Also written to OUT.json. All outputs are written, or none.
    """
    out = Path(out)
    _check_output(out)
    try:
        check_energy(energy)
    except EnergyError as e:
        raise DanceError(str(e)) from None
    if preview is not None:
        preview = _check_preview(preview, preview_fps, preview_size)
    timings = Timings()
    ch = character_files.load(character)
    try:
        check_basis(options.exploration, ch.dof_count)
    except ValueError as e:
        raise DanceError(str(e)) from None
    if vocabulary is not None:
        try:
            saved = load_saved(ch, vocabulary)
        except VocabularyError as e:
            raise DanceError(str(e)) from None
        vocab, vocab_key, cached, folder = saved, Path(vocabulary).resolve().name, True, Path(vocabulary)
    with timings.stage("music"):
        music = analyze(song, tempo=tempo, beats=beats)
    if vocabulary is None:
        options = replace(options, exploration=replace(options.exploration, space=space_of(energy)))
        artifacts = prepare(ch, options, progress, timings)
        vocab, vocab_key, cached = artifacts.vocabulary, artifacts.folder.name, artifacts.cached
        folder = artifacts.folder
    analysis = music.to_dict()
    danced, index = limit_energy(ch, vocab, vocab_key, energy, controller)
    with timings.stage("tempo checks"):
        checks = tempo_validity(ch, vocab.moves, bracket(music.tempo), folder, workers=options.babble.workers)
        playable_here = playable(checks, music.tempo, vocab.holders)
        marks = beat_marks(ch, vocab.moves, vocab.own_lags, bracket(music.tempo), folder,
                           workers=options.babble.workers) if options.beat_marks else {}
        # the best-marking share is of the moves this energy may dance
        marking = on_the_beat({t: m[index] for t, m in marks.items()}, music.tempo,
                              None if vocab.holders is None else [vocab.holders[i] for i in index],
                              among=playable_here[index])
        allowed = playable_here[index] & marking

    def searched(locked: dict[int, int] | None, cut: np.ndarray) -> list[int]:
        return choreograph(music.count_melody(), music.count_segment(), danced.features, danced.graph,
                           beam_width=options.beam_width, seed=options.seed, locked=locked, allowed=cut).moves

    def search(locked: dict[int, int] | None = None, per_count: np.ndarray | None = None) -> list[int]:
        # a count chosen anew after a fall (the first one `locked` leaves) may take any move that stands
        return searched(locked, allowed if per_count is None else per_count & after_a_fall(
            playable_here[index], allowed, len(per_count), len(locked or {})))

    def search_standing(locked: dict[int, int] | None = None, per_count: np.ndarray | None = None) -> list[int]:
        return searched(locked, playable_here[index] if per_count is None else per_count & playable_here[index])

    with timings.stage("choreography"):
        moves = search()
    report, perf = perform_dance(ch, danced, vocab_key, analysis, moves, song, out, controller, fps=options.fps,
                                 progress=progress, timings=timings, cached=cached, energy=energy,
                                 rechoose=search, retries=options.fall_retries,
                                 unmarked=search_standing if (playable_here[index] & ~marking).any() else None)
    report.tempo_left_out = [int(i) for i in np.flatnonzero(~playable_here[index])]
    report.beat_left_out = [int(i) for i in np.flatnonzero(playable_here[index] & ~marking)]
    json_path, png_path = out.with_suffix(".json"), out.with_suffix(".png")
    with timings.stage("export"):
        try:
            plot_profile(png_path, perf.speed_times, perf.body_speed, music.beats, music.melody_line,
                         music.eight_counts, title=f"{ch.name} dancing to {Path(song).name}")
        except BaseException:
            out.unlink(missing_ok=True)
            raise
    report.outputs = {"usd": str(out), "json": str(json_path), "png": str(png_path)}
    if preview is not None:
        with timings.stage("preview"):
            try:
                write_preview(preview, ch, perf, song, fps=preview_fps, size=preview_size,
                              progress=lambda done, total: progress("preview", done, total))
            except BaseException:  # all outputs or none, as for the other failures
                out.unlink(missing_ok=True)
                png_path.unlink(missing_ok=True)
                raise
        report.outputs["preview"] = str(preview)
    report.timings = {k: round(v, 3) for k, v in timings.stages.items()}
    write_json(json_path, report.to_dict())
    return report
