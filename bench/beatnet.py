"""BeatNet 1.1.3 as a tracker of its own for the benchmark (issue 24): its network and its offline decoding.

BeatNet (Heydari, Cwitkowitz & Duan, ISMIR 2021; code and weights CC BY 4.0) is the one tracker
on the package registries whose licence would let it ship. Its wheel carries its weights but
pins numba 0.54 and imports pyaudio, madmom and matplotlib from its main module, so it is
installed without its dependencies (`INSTALL`, which `make` does) and only its weights are
read from it (`bench.convert_beatnet` makes service/music/beatnet_weights.npz of them). Its
offline mode is rebuilt here: the network as the product runs it (`beatnet_model`, equal to
the wheel's PyTorch network to float precision, tests/music/test_beatnet_model.py) and
madmom's downbeat DBN over bars of 2, 3 and 4 beats at 50 frames a second (madmom-infer's),
as `BeatNet(1, mode="offline", inference_model="DBN")` decodes.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

import librosa
import numpy as np
from madmom_infer.features.downbeats import DBNDownBeatTrackingProcessor

from service.music import beatnet_model

MODELS = {1: "model_1_weights.pt", 2: "model_2_weights.pt", 3: "model_3_weights.pt"}  # the wheel's three
INSTALL = "pip install --no-deps BeatNet==1.1.3"


def available() -> bool:
    """Whether BeatNet's package is installed (its weights are all that is read from it)."""
    return importlib.util.find_spec("BeatNet") is not None


def weights_path(model: int = 1) -> Path:
    """The wheel's PyTorch weights of BeatNet's model `model` (1, 2 or 3)."""
    spec = importlib.util.find_spec("BeatNet")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(f"BeatNet is not installed: {INSTALL}")
    return Path(list(spec.submodule_search_locations)[0]) / "models" / MODELS[model]


@lru_cache(maxsize=1)
def _decoder() -> DBNDownBeatTrackingProcessor:
    return DBNDownBeatTrackingProcessor(beats_per_bar=[2, 3, 4], fps=beatnet_model.FPS)


def track(y: np.ndarray, sr: int) -> tuple[np.ndarray, np.ndarray]:
    """Beat and downbeat times (s): BeatNet's model 1 decoded by madmom's downbeat DBN, as its offline mode does."""
    model = beatnet_model.load()
    if model is None:
        raise RuntimeError(f"{beatnet_model.WEIGHTS} is missing: python -m bench.convert_beatnet")
    y = np.asarray(y, dtype=np.float32)
    if sr != beatnet_model.SR:
        y = librosa.resample(y, orig_sr=sr, target_sr=beatnet_model.SR)
    p = model.probabilities(beatnet_model.features(y, beatnet_model.SR))
    decoded = np.asarray(_decoder()(np.ascontiguousarray(p[:, :2], dtype=np.float64))).reshape(-1, 2)
    return decoded[:, 0], decoded[decoded[:, 1] == 1, 0]
