"""Convert BeatNet 1.1.3's model 1 weights (PyTorch, CC BY 4.0) to service/music/beatnet_weights.npz.

The learned tracker runs BeatNet's network in numpy (service/music/beatnet_model.py), so the
weights are kept as plain arrays under their PyTorch names, float32, unchanged. Needs BeatNet's
wheel installed without its dependencies (`pip install --no-deps BeatNet==1.1.3`, which `make`
does) and torch; tests/music/test_beatnet_model.py fails when the file drifts from the wheel.

    python -m bench.convert_beatnet
"""

from __future__ import annotations

import sys

import numpy as np

from bench import beatnet
from service.music import beatnet_model


def wheel_weights(model: int = 1) -> dict[str, np.ndarray]:
    """The state dict of BeatNet's model `model` as float32 arrays."""
    import torch

    state = torch.load(beatnet.weights_path(model), map_location="cpu")
    return {k: v.numpy().astype(np.float32) for k, v in state.items()}


def main() -> int:
    if not beatnet.available():
        print(f"BeatNet is not installed: {beatnet.INSTALL}", file=sys.stderr)
        return 1
    weights = wheel_weights()
    tmp = beatnet_model.WEIGHTS.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **weights)
    tmp.replace(beatnet_model.WEIGHTS)
    print(f"wrote {beatnet_model.WEIGHTS} ({sum(v.size for v in weights.values())} weights)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
