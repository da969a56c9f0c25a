"""Train the committed beat model (service/music/beat_model.npz) on the train split of bench/realmusic.py.

The held-out split is never read here. A tenth of the train split's pieces is kept
aside to print a validation F-measure per run, so a bad run shows before the benchmark.
The pseudo-labelled recordings of bench/pseudolabels.py are trained on too (`--pseudo 0`
leaves them out); their labels are a tracker's, so they are never used to validate. The
train split's sequencer productions are left out unless `--productions 1`.
The aside pieces share their packages with the fitted ones, so they show a bad run but
not how the model meets a composer it has not heard: `--leave-out PACKAGE` trains without
one train package and reports on its songs instead (for choosing between configurations;
the committed model is trained on every package).

    python -m bench.train_beat_model              # about the default config, writes the model
    python -m bench.train_beat_model --epochs 2 --out /tmp/m.npz   # a smoke run
    python -m bench.train_beat_model --leave-out mma --out /tmp/m.npz  # a package it never heard
"""

from __future__ import annotations

import argparse
import hashlib
import time
from dataclasses import replace
from pathlib import Path

import mir_eval
import numpy as np

from bench.pseudolabels import pseudo_corpus
from bench.realmusic import SOURCES, WITHOUT_PRODUCTIONS, corpus
from service.learning.beat_training import BeatTrainConfig, recorded, save, train
from service.music import analysis as music
from service.music import beat_model


def aside_for_validation(song) -> bool:
    """Every tenth piece of the train split, by a hash of its name without the soundfont."""
    piece = f"{song.source}/{song.name.rsplit(' (', 1)[0]}"
    return int(hashlib.sha1(piece.encode()).hexdigest(), 16) % 10 == 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=BeatTrainConfig.epochs)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(beat_model.MODEL))
    parser.add_argument("--recorded", type=int, default=1,
                        help="copies of each rendered training song made to sound recorded "
                             "(beat_training.recorded); 0 trains on the clean renders alone (default: 1)")
    parser.add_argument("--pseudo", type=int, default=1,
                        help="1 trains on bench/pseudolabels.py's recordings too, 0 leaves them out (default: 1)")
    parser.add_argument("--productions", type=int, default=0,
                        help="1 fits the train split's sequencer productions too (LMMS and Hydrogen demos; tried, "
                             "not adopted: docs/design/music.md), 0 leaves them out as the committed model did (default: 0)")
    parser.add_argument("--channels", type=int, default=BeatTrainConfig.channels,
                        help="the network's width (default: %(default)s)")
    parser.add_argument("--leave-out", default=None, metavar="PACKAGE",
                        help="a train package to leave out of fitting and validate on instead of the aside pieces")
    args = parser.parse_args()
    if args.leave_out is not None and Path(args.out).resolve() == beat_model.MODEL.resolve():
        raise SystemExit("--leave-out trains a model without one package, which is never the committed one: "
                         "give --out a path of its own (e.g. /tmp/m.npz)")
    songs = corpus("train", SOURCES if args.productions else WITHOUT_PRODUCTIONS)  # they come last: seeds are kept
    if args.leave_out is not None and args.leave_out not in {s.source for s in songs}:
        raise SystemExit(f"--leave-out {args.leave_out}: not a train package of bench/realmusic.py "
                         f"(one of {', '.join(sorted({s.source for s in songs}))})")
    feats, copies = [], []
    for i, s in enumerate(songs):
        y, sr = music.load_audio(s.path)
        feats.append((beat_model.features(y, sr), s.beats, s.downbeats))
        rng = np.random.default_rng([args.seed, i])
        copies.append([(beat_model.features(recorded(y, sr, rng), sr), s.beats, s.downbeats)
                       for _ in range(args.recorded if s.kind.startswith("midi render") else 0)])
    if args.leave_out is None:  # by piece, so no soundfont of a checked piece is fitted
        aside = [aside_for_validation(s) for s in songs]
    else:
        aside = [s.source == args.leave_out for s in songs]
    fit = [f for f, a in zip(feats, aside) if not a] + [c for cs, a in zip(copies, aside) if not a for c in cs]
    if args.pseudo:  # recordings already: no recorded copies, and never aside (their labels are not truth)
        pseudo = pseudo_corpus()
        fit += [(beat_model.features(*music.load_audio(s.path)), s.beats, s.downbeats) for s in pseudo]
        print(f"{len(pseudo)} pseudo-labelled recordings")
    check = [(f, s) for f, s, a in zip(feats, songs, aside) if a]
    check_recorded = [(cs[0], s) for cs, s, a in zip(copies, songs, aside) if a and cs]
    config = replace(BeatTrainConfig(), epochs=args.epochs, seed=args.seed, channels=args.channels)
    t = time.perf_counter()
    weights = train(fit, config)
    print(f"trained on {len(fit)} songs in {time.perf_counter() - t:.0f} s")
    path = save(weights, Path(args.out))
    model = beat_model.load(path)
    for label, pieces in (("clean", check), ("recorded", check_recorded)):
        if not pieces:
            continue
        scores = []
        for (X, _, _), song in pieces:
            beats, _ = beat_model.decode(model.activations(X))
            scores.append(mir_eval.beat.f_measure(song.beats, beats, 0.07))
        where = f"{args.leave_out}, left out" if args.leave_out else "kept aside"
        print(f"validation (train split, {len(pieces)} songs {where}, {label}): mean F {np.mean(scores):.3f}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
