"""The main job: a song and a character in, a USD dance clip with its report out.

Each stage is a module of its own; this file only runs them in order, caches the
character's artifacts and times every stage.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from exporters.usd import Clip, write_clip
from service.body import character as characters
from service.music import analysis as music_stage
from service.body.character import Character
from service.dance.choreography import choreograph_song
from service.dance.performance import beat_alignment_score, kinematic_beats, perform
from service.dance.preparation import DanceOptions, prepare
from service.dance.vocabulary import Vocabulary
from service.progress import Progress, Timings, silent
from service.seeing.plots import plot_profile
from service.store import write_json

class DanceError(RuntimeError):
    """A dance that cannot be made; the message names the problem and what to do."""


def _check_output(out: Path) -> None:
    if out.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise DanceError(f"output {out} must end in .usda, .usdc or .usd")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise DanceError(f"cannot write {out}: folder {folder} does not exist (create it or choose another -o)")
    if not os.access(folder, os.W_OK):
        raise DanceError(f"cannot write {out}: folder {folder} is not writable (choose another -o)")


def _check_preview(path, fps: float, size: tuple[int, int]) -> Path:
    from service.seeing.preview import PreviewError, check_preview_path, check_size

    try:
        check_size(size)
        if not (np.isfinite(fps) and fps > 0):
            raise PreviewError(f"preview fps must be positive, got {fps}")
        return check_preview_path(path)
    except PreviewError as e:
        raise DanceError(str(e)) from None


def _saved_vocabulary(character: Character, folder) -> Vocabulary:
    from service.learning.discovery import DiscoveryError, load_vocabulary

    try:
        return load_vocabulary(character, folder)
    except DiscoveryError as e:
        raise DanceError(str(e)) from None


def dance(song: str | os.PathLike, character: str | os.PathLike = "salamander", out: str | os.PathLike = "out/dance.usda",
          options: DanceOptions = DanceOptions(), progress: Progress = silent, preview: str | os.PathLike | None = None,
          preview_fps: float = 30.0, preview_size: tuple[int, int] = (640, 360), controller: str = "auto",
          vocabulary: str | os.PathLike | None = None) -> dict:
    """Make the dance and write OUT.usda, OUT.json and OUT.png, and the video `preview` if given; returns the report.

    `vocabulary` is a folder saved by `coactive moves`, danced instead of the cached one.
    """
    out = Path(out)
    _check_output(out)
    if preview is not None:
        preview = _check_preview(preview, preview_fps, preview_size)
    timings = Timings()
    ch = characters.load(character)
    saved = _saved_vocabulary(ch, vocabulary) if vocabulary is not None else None
    with timings.stage("music"):
        music = music_stage.analyze(song)
    if saved is None:
        artifacts = prepare(ch, options, progress, timings)
        vocab, vocab_key, cached = artifacts.vocabulary, artifacts.folder.name, artifacts.cached
    else:
        vocab, vocab_key, cached = saved, Path(vocabulary).resolve().name, True
    with timings.stage("choreography"):
        chor = choreograph_song(music, vocab.features, vocab.graph, beam_width=options.beam_width, seed=options.seed)
    score = vocab.score(music.beats, music.count_beats, chor.moves, music.duration)
    from service.learning.dance_policy import TrainingError, choose_controller, perform_with_policy

    try:
        controller_name, policy = choose_controller(ch, vocab_key, controller)
    except TrainingError as e:
        raise DanceError(str(e)) from None
    with timings.stage("performance"):
        play = lambda dt: progress("performance", dt, music.duration)  # noqa: E731
        if policy is None:
            perf = perform(ch, score, lead=vocab.lag, fps=options.fps, progress=play)
        else:
            perf = perform_with_policy(ch, score, policy, lead=vocab.lag, fps=options.fps, progress=play)
    danced = music.beats[(music.beats >= music.eight_counts[0, 0]) & (music.beats <= music.eight_counts[-1, 1])]
    motion_beats = kinematic_beats(perf.speed_times, perf.body_speed)
    bas = beat_alignment_score(danced, motion_beats, sigma=0.05)
    counts = [
        {"index": i, "start": float(s), "end": float(e), "move": int(m), "lead": vocab.lag + float(lead)}
        for i, ((s, e), m, lead) in enumerate(zip(music.eight_counts, chor.moves, score.leads))
    ]
    report = {
        "song": str(Path(song)),
        "character": ch.name,
        "character_warnings": list(ch.warnings),
        "tempo": float(music.tempo),
        "duration": float(music.duration),
        "beats": [float(b) for b in music.beats],
        "eight_counts": counts,
        "choreography": chor.to_dict(),
        "fell": perf.fell,
        "fall_time": perf.fall_time,
        "fall_reason": perf.fall_reason,
        "beat_alignment_score": bas,
        "beat_alignment_sigma": 0.05,
        "lag_compensation": vocab.lag,
        "controller": controller_name,
        "vocabulary_size": len(vocab),
        "artifacts_cached": cached,
        "frames": len(perf.frame_times),
        "fps": perf.fps,
    }
    json_path, png_path = out.with_suffix(".json"), out.with_suffix(".png")
    with timings.stage("export"):
        clip = Clip(fps=perf.fps, link_names=[l.name for l in ch.links], positions=perf.link_positions,
                    orientations=perf.link_orientations)
        plot_profile(png_path, perf.speed_times, perf.body_speed, music.beats, music.melody_line,
                     music.eight_counts, title=f"{ch.name} dancing to {Path(song).name}")
        try:
            write_clip(out, ch, clip, audio_path=song,
                       layer_data={"choreography": counts, "tempo": float(music.tempo), "fell": perf.fell})
        except Exception:
            png_path.unlink(missing_ok=True)
            raise
    outputs = {"usd": str(out), "json": str(json_path), "png": str(png_path)}
    if preview is not None:
        from service.seeing.preview import write_preview

        with timings.stage("preview"):
            try:
                write_preview(preview, ch, perf, song, fps=preview_fps, size=preview_size,
                              progress=lambda done, total: progress("preview", done, total))
            except BaseException:  # all outputs or none, as for the other failures
                out.unlink(missing_ok=True)
                png_path.unlink(missing_ok=True)
                raise
        outputs["preview"] = str(preview)
    report["timings"] = {k: round(v, 3) for k, v in timings.stages.items()}
    report["outputs"] = outputs
    write_json(json_path, report)
    return report
