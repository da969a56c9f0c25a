"""The heavy work the service hands to its executor: analysis, babble and move discovery, performance.

Each function is module-level (so it pickles for a worker process), takes plain data and
returns plain data, and reports progress through `progress(stage, done, total)`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

Progress = Callable[[str, float, float], None]  # (stage, done, total)


def _noop(stage: str, done: float, total: float) -> None:
    pass


@dataclass(frozen=True)
class ServiceOptions:
    """The service's knobs for the pipeline; tests and benchmarks make them small."""

    babble_episodes: int = 200
    moves: int = 24
    beam_width: int = 8
    seed: int = 0
    fps: float = 30.0

    def dance(self):
        """The pipeline's DanceOptions for these knobs."""
        from service.babble import BabbleConfig
        from service.moves import ExplorationConfig
        from service.pipeline import DanceOptions

        return DanceOptions(babble=BabbleConfig(episodes=self.babble_episodes, seed=self.seed),
                            exploration=ExplorationConfig(count=self.moves, seed=self.seed),
                            beam_width=self.beam_width, fps=self.fps, seed=self.seed)


def vocabulary_folder(character, options: ServiceOptions) -> Path:
    """Where `pipeline.prepare` caches this character's artifacts for these options."""
    from service.pipeline import artifact_folder

    return artifact_folder(character, options.dance())


def vocabulary_ready(character, options: ServiceOptions) -> bool:
    return (vocabulary_folder(character, options) / "complete").exists()


def analyze_song(path: str, progress: Progress = _noop) -> dict:
    from service.music import analyze

    return analyze(path).to_dict()


def build_vocabulary(character: str, options: ServiceOptions, progress: Progress = _noop) -> dict:
    """Babble, coactivations and move discovery (or the cached result)."""
    from service import character as characters
    from service.pipeline import prepare

    artifacts = prepare(characters.load(character), options.dance(), progress)
    return {"vocabulary_size": len(artifacts.vocabulary), "cached": artifacts.cached}


def perform_dance(character: str, options: ServiceOptions, song_path: str, analysis: dict, moves: list[int],
                  out: str, progress: Progress = _noop) -> dict:
    """Play the dance in physics, write the USD clip to `out` and return the report."""
    from exporters.usd import Clip, write_clip
    from service import character as characters
    from service.performance import Score, beat_alignment_score, kinematic_beats, perform
    from service.vocabulary import Vocabulary

    ch = characters.load(character)
    folder = vocabulary_folder(ch, options)
    if not (folder / "complete").exists():
        raise RuntimeError(f"the vocabulary of {character} is not built; start a vocabulary job first")
    vocab = Vocabulary.load(folder)
    beats = np.asarray(analysis["beats"])
    eight_counts = np.asarray(analysis["eight_counts"])
    duration = float(analysis["duration"])
    score = Score(beats=beats, count_beats=np.asarray(analysis["count_beats"]),
                  moves=[vocab.moves[m] for m in moves], duration=duration)
    perf = perform(ch, score, lead=vocab.lag, fps=options.fps,
                   progress=lambda dt: progress("performance", dt, duration))
    danced = beats[(beats >= eight_counts[0, 0]) & (beats <= eight_counts[-1, 1])]
    bas = beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed), sigma=0.05)
    counts = [{"index": i, "start": float(s), "end": float(e), "move": int(m)}
              for i, ((s, e), m) in enumerate(zip(eight_counts, moves))]
    clip = Clip(fps=perf.fps, link_names=[l.name for l in ch.links], positions=perf.link_positions,
                orientations=perf.link_orientations)
    write_clip(out, ch, clip, audio_path=song_path,
               layer_data={"choreography": counts, "tempo": float(analysis["tempo"]), "fell": perf.fell})
    return {
        "character": ch.name, "tempo": float(analysis["tempo"]), "duration": duration,
        "beats": [float(b) for b in beats], "eight_counts": counts, "fell": perf.fell,
        "fall_time": perf.fall_time, "fall_reason": perf.fall_reason, "beat_alignment_score": bas,
        "beat_alignment_sigma": 0.05, "lag_compensation": vocab.lag, "vocabulary_size": len(vocab),
        "frames": len(perf.frame_times), "fps": perf.fps, "audio": os.path.basename(song_path),
    }
