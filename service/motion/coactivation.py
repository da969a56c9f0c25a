"""Babble-informed coactivations (seed §3.1.2): an SVD of the pose corpus.

With the corpus X (m poses by n DOFs) decomposed as X = U Σ Vᵀ, the rows of ΣVᵀ are
joint-coordination vectors ranked by singular value; a few of them, C(k), span a
low-dimensional control space in which target joint angles are u = a·C(k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIGN_TIE = 1e-6  # entries of a row within this share of its largest magnitude count as tied for its sign


@dataclass
class Coactivations:
    basis: np.ndarray  # (n, n): row i is the i-th coactivation, ΣVᵀ, ranked
    singular_values: np.ndarray  # (n,) descending

    def matrix(self, k: int) -> np.ndarray:
        """C(k): the top-k coactivations, (k, n)."""
        if not 1 <= k <= len(self.singular_values):
            raise ValueError(f"k must be between 1 and {len(self.singular_values)}, got {k}")
        return self.basis[:k]

    def targets(self, excitation: np.ndarray) -> np.ndarray:
        """Target joint angles u = a·C(k) for excitations a of the top-k coactivations."""
        a = np.atleast_2d(excitation)
        out = a @ self.matrix(a.shape[-1])
        return out[0] if np.ndim(excitation) == 1 else out

    def explained(self) -> np.ndarray:
        """Cumulative share of the corpus' energy captured by the top-k coactivations."""
        e = self.singular_values**2
        return np.cumsum(e) / e.sum()

    def save(self, path) -> None:
        np.savez_compressed(path, basis=self.basis, singular_values=self.singular_values)

    @classmethod
    def load(cls, path) -> "Coactivations":
        """Coactivations saved by `save`, each row under today's `sign_convention` (a file saved under an
        older one gets the same rows as a fresh SVD of its corpus)."""
        z = np.load(path)
        basis = z["basis"]
        return cls(basis * sign_convention(basis)[:, None], z["singular_values"])


def sign_convention(rows: np.ndarray) -> np.ndarray:
    """The sign (1 or -1) that each row takes so that its first largest entry is positive.

    An SVD gives each singular vector up to its sign, so a row is flipped until the entry of
    largest magnitude is positive. A mirrored babble gives rows whose left and right entries
    are equally large to the last bits, and which of the two the rounding makes larger
    differs between LAPACK builds and runs: so the first of the entries within `SIGN_TIE`
    of the largest decides, which no rounding changes.

    Parameters
    ----------
    rows : array_like
        (k, n) vectors, e.g. coactivations.

    Returns
    -------
    np.ndarray
        (k,) of 1 and -1; an all-zero row gets 1.
    """
    rows = np.atleast_2d(np.asarray(rows, dtype=float))
    mag = np.abs(rows)
    first = np.argmax(mag >= mag.max(axis=1, keepdims=True) * (1 - SIGN_TIE), axis=1)
    signs = np.sign(rows[np.arange(len(rows)), first])
    signs[signs == 0] = 1
    return signs


def coactivations(poses: np.ndarray) -> Coactivations:
    """Ranked coactivations of a pose corpus, by SVD.

    Parameters
    ----------
    poses : array_like
        (m, n) corpus of m >= 2 poses over n DOFs.

    Returns
    -------
    Coactivations
        The (n, n) basis ΣVᵀ, rows ranked by singular value with a reproducible sign, and
        the singular values (padded with zeros when m < n).

    Raises
    ------
    ValueError
        For a corpus that is not 2-D or holds fewer than two poses.
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or len(poses) < 2:
        raise ValueError(f"need a (poses, DOFs) corpus of at least two poses, got shape {poses.shape}")
    _, s, vt = np.linalg.svd(poses, full_matrices=False)
    n = poses.shape[1]
    if len(s) < n:  # fewer poses than DOFs: pad with null directions
        s = np.concatenate([s, np.zeros(n - len(s))])
        _, _, vt = np.linalg.svd(np.vstack([poses, np.zeros((n - len(poses), n))]))
    # a sign convention makes the basis reproducible across LAPACK builds
    return Coactivations(basis=s[:, None] * vt * sign_convention(vt)[:, None], singular_values=s)


def span_share(motion: np.ndarray, basis: np.ndarray) -> float:
    """Share of a motion's joint-angle variance that lies in the span of `basis` rows.

    Parameters
    ----------
    motion : array_like
        (T, n) joint angles over time (a performance, or a move's poses).
    basis : array_like
        (k, n) coactivations, e.g. `Coactivations.matrix(k)`.

    Returns
    -------
    float
        |P x|² / |x|² summed over time for the motion x about its mean, P the projection onto the
        span: 1 when the joints move only as the coactivations coordinate them, k / n on average
        for a random k-dimensional basis and a motion spread evenly over the DOFs.
    """
    x = np.asarray(motion, dtype=float)
    x = x - x.mean(axis=0)
    total = float((x ** 2).sum())
    if total <= 0:
        raise ValueError("the motion does not move: no share of it lies anywhere")
    q, _ = np.linalg.qr(np.asarray(basis, dtype=float).T)
    return float(((x @ q) ** 2).sum() / total)
