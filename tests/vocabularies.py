"""Synthetic move vocabularies for tests of the choreographer and the move graph."""

import numpy as np

from service.motion.move_graph import MoveFeatures


def random_vocabulary(q, d=12, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(q):
        profile = rng.uniform(0.5, 3.0) * (1 + np.sin(np.linspace(0, 2 * np.pi, 32) * rng.integers(1, 4) + rng.uniform(0, 6)))
        out.append(MoveFeatures(profile, profile.mean(), rng.uniform(0.05, 0.3), rng.uniform(0, 0.01),
                                str(rng.choice(["forward", "backward", "still"])), rng.random(d) < 0.4))
    return out
